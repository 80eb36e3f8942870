"""rosbag2 bags with MCAP storage: writing, reading and recovery (no rclpy here)."""
from .errors import BagError
from .files import require_regular_file
from .reader import BagMessage, BagReader, TopicMetadata
from .recover import RecoveryReport, recover_bag
from .writer import BagWriter, message_definition

__all__ = ['BagError', 'BagMessage', 'BagReader', 'BagWriter', 'RecoveryReport',
           'TopicMetadata', 'message_definition', 'recover_bag', 'require_regular_file']
