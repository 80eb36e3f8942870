"""rosbag2 bags with MCAP storage: writing, reading and recovery (no rclpy here)."""
from .errors import BagError
from .reader import BagMessage, BagReader, RecoveryReport, TopicMetadata, recover_bag
from .writer import BagWriter, message_definition

__all__ = ['BagError', 'BagMessage', 'BagReader', 'BagWriter', 'RecoveryReport',
           'TopicMetadata', 'message_definition', 'recover_bag']
