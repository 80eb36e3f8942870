"""The RESULTS.md figure generator runs and writes the paper's figures 4-7."""
from gyrocompass_ros.analysis.cli import results


def test_results_regenerates_figures(tmp_path, capsys):
    assert results.main(['--out', str(tmp_path)]) == 0
    for name in ('fig4_single', 'fig5_double', 'fig6_swing', 'fig7_kalman'):
        assert (tmp_path / f'{name}.png').stat().st_size > 20_000
    out = capsys.readouterr().out
    assert 'double_error_deg' in out and 'two_position_error_120s_deg' in out
