"""bench.progress: stage, count, rate and ETA on stderr; quiet for CI."""
from bench import progress


def test_quiet_and_env(monkeypatch, capsys):
    monkeypatch.setenv("NGEL_PROGRESS", "1")
    assert progress.enabled() and not progress.enabled(quiet=True)
    monkeypatch.setenv("NGEL_PROGRESS", "0")
    assert not progress.enabled()
    for _ in progress.iterate(range(3), "stage-x", "frame"):
        pass
    progress.stage("render")
    assert capsys.readouterr().err == ""


def test_bar_shows_stage_count_rate_eta(monkeypatch, capsys):
    monkeypatch.setenv("NGEL_PROGRESS", "1")
    progress.stage("render")
    b = progress.bar(4, "replay", "frame", leave=True)  # the final line stays
    for _ in range(4):
        b.update(1)
    b.close()
    err = capsys.readouterr().err
    assert "[render]" in err and "replay" in err and "4/4" in err and "frame/s" in err and "<" in err  # elapsed<ETA
