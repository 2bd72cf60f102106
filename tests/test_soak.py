"""The soak command (python -m gimbal_gym.tools.soak) at a tiny size: it runs, churns, reports
its resident memory and fails on growth beyond the limit."""

import re

import pytest

from gimbal_gym.tools import soak


def test_tiny_soak_reports_memory_and_churn(capsys):
    code = soak.main(
        [
            "--steps",
            "60000",
            "--num-envs",
            "64",
            "--threads",
            "1",
            "--warmup",
            "100",
            "--churn-every",
            "20",
            "--episode-seconds",
            "0.05",
            "--max-growth",
            "50",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    values = dict(re.findall(r"^([a-z ]+): (.*)$", out, re.M))
    assert values["environment steps"].startswith("60032 ")  # whole batch steps
    start = float(values["rss start"].split()[0])
    end = float(values["rss end"].split()[0])
    growth = float(values["rss growth"].split()[0])
    assert start > 0 and end > 0 and growth == pytest.approx(100 * (end - start) / start, abs=0.01)
    ends, churns, refused = map(int, re.findall(r"\d+", values["episode ends"]))
    assert ends > 64 and churns == 938 // 20 and refused == churns


def test_soak_fails_when_memory_grows_beyond_the_limit(monkeypatch, capsys):
    sizes = iter([100 * 2**20, 200 * 2**20])
    monkeypatch.setattr(soak, "rss_bytes", lambda: next(sizes))
    code = soak.main(["--steps", "1000", "--num-envs", "8", "--warmup", "10", "--threads", "1"])
    assert code == 1
    assert "rss growth: +100.000 %" in capsys.readouterr().out


def test_soak_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit) as info:
        soak.main(["--steps", "0"])
    assert info.value.code == 2 and "--steps" in capsys.readouterr().err
