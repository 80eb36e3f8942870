"""Building a schema from a mapping (core/schema.py): what happens to unknown names."""
import pytest

from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.schema import ParameterError


def test_from_mapping_refuses_an_unknown_name_by_default():
    with pytest.raises(ParameterError, match="'lattitude_deg'.*unknown parameter for PlatformParams"):
        PlatformParams.from_mapping({'lattitude_deg': 45.0})


def test_from_mapping_can_ignore_the_names_of_other_schemas():
    values = {'latitude_deg': 45.0, 'method': 'double', 'real_time_factor': 20.0}
    p = PlatformParams.from_mapping(values, unknown='ignore')
    assert p.latitude_deg == 45.0 and p == PlatformParams(latitude_deg=45.0)
    assert PlatformParams.unknown_names(values) == ['method', 'real_time_factor']
    assert AlignmentParams.from_mapping(values, unknown='ignore').method == 'double'


def test_from_mapping_validates_the_known_names():
    with pytest.raises(ParameterError, match="'latitude_deg'"):
        PlatformParams.from_mapping({'latitude_deg': 95.0, 'other': 1}, unknown='ignore')
    with pytest.raises(ValueError, match='unknown must be'):
        PlatformParams.from_mapping({}, unknown='warn')
