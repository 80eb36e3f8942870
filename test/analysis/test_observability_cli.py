"""The observability command prints the ranks 10 / 8 / 10 and the unobservable pairs."""
from gyrocompass_ros.analysis.cli.observability import main


def test_cli_prints_ranks_and_null_space(capsys):
    assert main(['--params-file', 'config/paper.yaml']) == 0
    out = capsys.readouterr().out
    assert 'paper         rank 10' in out
    assert 'consistent    rank  8' in out
    assert 'two_position  rank 10' in out
    assert 'u_xi' in out and 'drift_bar_x' in out


def test_cli_bad_params_file_is_one_line(capsys):
    assert main(['--params-file', 'no/such/file.yaml']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'observability:' in err
