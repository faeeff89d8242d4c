"""The campaign command (drake_pbds.commands.campaign): its report, its
determinism across workers and --replay, its exit codes, its handling of
crashes, bad arguments and SIGTERM. The draws, runs and engines themselves:
tests/analysis/test_campaign_runs.py."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from drake_pbds.analysis import campaign as runs
from drake_pbds.analysis.campaign_draws import run_seed
from drake_pbds.commands import campaign

REQUIRED_KEYS = {"runs", "converged_fraction", "obstacle_clearance_min_m",
                 "obstacle_penetrations", "limit_violations", "qp_fallbacks", "nan_outputs",
                 "crashes", "failures"}
BASE = str(campaign.DEFAULT_SCENARIO)


def parse(*argv) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    campaign.add_arguments(parser)
    return parser.parse_args(list(argv))


def _comparable(res: dict) -> dict:
    out = {k: v for k, v in res.items() if k not in ("wall_s", "code")}  # code: the CLI stamps it
    return json.loads(json.dumps(out))


@pytest.mark.slow
@pytest.mark.heavy
def test_small_campaign_in_workers_is_deterministic_and_reported(tmp_path):
    out = tmp_path / "c.json"
    code = campaign.run(parse("--n", "3", "--seed", "5", "--duration", "0.3", "--workers", "2",
                              "--json", str(out), "--quiet"))
    data = json.loads(out.read_text())
    assert REQUIRED_KEYS <= set(data)
    assert data["runs"] == 3 and len(data["results"]) == 3
    assert data["crashes"] == 0 and data["nan_outputs"] == 0
    assert data["limit_violations"] == 0 and data["obstacle_penetrations"] == 0
    assert code == 0
    # 0.3 s is too short to converge: every run is a failure, with its seed and reason
    assert data["converged_fraction"] == 0.0
    assert [f["seed"] for f in data["failures"]] == [run_seed(5, i) for i in range(3)]
    assert all(f["reason"].startswith("not converged: final goal distance")
               for f in data["failures"])
    assert data["obstacle_clearance_min_m"] == min(
        r["metrics"]["obstacle_clearance_min_m"] for r in data["results"])
    # the same seed in this process gives the same runs
    here = runs.run_campaign(3, 5, BASE, 0.3, workers=0)
    assert [_comparable(r) for r in here] == [_comparable(r) for r in data["results"]]
    # and --replay reruns one of them
    replay = runs.run_one({"index": 0, "seed": data["failures"][1]["seed"], "base": BASE,
                               "duration": 0.3})
    assert _comparable({**replay, "index": 1}) == _comparable(data["results"][1])


def test_a_crash_is_reported_not_raised(monkeypatch, tmp_path):
    import drake_pbds.scenario.diagram

    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(drake_pbds.scenario.diagram, "simulate", boom)
    out = tmp_path / "c.json"
    code = campaign.run(parse("--n", "1", "--seed", "1", "--workers", "0", "--json", str(out),
                              "--quiet"))
    data = json.loads(out.read_text())
    assert code == 1
    assert data["crashes"] == 1 and data["converged_fraction"] == 0.0
    assert all(f["reason"] == "crash: RuntimeError: boom" for f in data["failures"])


@pytest.mark.slow
def test_python_dash_m_entry_point(tmp_path):
    out = tmp_path / "c.json"
    env = {**os.environ}
    proc = subprocess.run([sys.executable, "-m", "drake_pbds.commands.campaign", "--n", "1", "--seed",
                           "1", "--duration", "0.05", "--workers", "1", "--json", str(out)],
                          capture_output=True, text=True, env=env, timeout=300,
                          cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stderr
    assert REQUIRED_KEYS <= set(json.loads(out.read_text()))
    assert '"converged_fraction"' in proc.stdout
    assert "[1/1] run 0" in proc.stderr


def test_bad_arguments(tmp_path, capsys):
    assert campaign.run(parse("--n", "0")) == 2
    assert campaign.run(parse("--duration", "-1")) == 2
    assert campaign.run(parse("--duration", "inf")) == 2
    assert campaign.run(parse("/no/such/file.yaml")) == 2
    # what the base file alone decides fails once, naming the file and the key
    bad = tmp_path / "bad_frame.yaml"
    bad.write_text(Path(BASE).read_text() + "robot: {tool_frame: nope}\n")
    capsys.readouterr()
    assert campaign.run(parse(str(bad), "--n", "2")) == 2
    err = capsys.readouterr().err
    assert "bad_frame.yaml" in err and "robot.tool_frame" in err and "'nope'" in err


@pytest.mark.slow
@pytest.mark.heavy
def test_sigterm_stops_the_campaign_cleanly():
    proc = subprocess.Popen([sys.executable, "-m", "drake_pbds.commands.campaign", "--n", "8", "--seed",
                             "1", "--duration", "1.0", "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    try:
        # the first finished run (any warning printed before it is skipped)
        lines = [proc.stderr.readline()]
        while not lines[-1].startswith("[1/8] run") and lines[-1] and len(lines) < 50:
            lines.append(proc.stderr.readline())
        assert lines[-1].startswith("[1/8] run"), lines
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert "interrupted; no report written" in err
    assert "[8/8]" not in err  # the runs not started were dropped


@pytest.mark.slow
@pytest.mark.heavy
def test_sigterm_with_a_log_keeps_the_runs_in_flight_and_reports_the_finished(tmp_path):
    log = tmp_path / "runs.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "drake_pbds.commands.campaign", "--n", "8",
                             "--seed", "1", "--duration", "0.5", "--workers", "2", "--log",
                             str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=Path(__file__).resolve().parents[2])
    try:
        line = proc.stderr.readline()
        while line and not line.startswith("[1/8] run"):
            line = proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)  # the second worker's run is in flight
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    kept = len(log.read_text().splitlines()) - 1
    assert 2 <= kept < 8  # the finished run and the one in flight, not those never started
    summary = json.loads(out)
    assert summary["complete"] is False and summary["runs"] == kept
    assert f"the report covers the {kept} finished runs of 8" in err


def test_the_ray_engine_without_a_cluster_is_a_clear_error(capsys):
    pytest.importorskip("ray")
    code = campaign.run(parse("--n", "1", "--engine", "ray", "--address", "ray://127.0.0.1:1",
                              "--quiet"))
    assert code == 2
    assert capsys.readouterr().err.startswith("error: --address ray://127.0.0.1:1")


def test_a_whole_arm_campaign_lets_each_scene_last_as_long_as_its_path_needs(monkeypatch,
                                                                              tmp_path):
    asked = []

    def run_campaign(n, seed, base, duration, workers, on_result=None, family="sphere", **_):
        asked.append((duration, family))
        return []

    monkeypatch.setattr(runs, "run_campaign", run_campaign)
    campaign.run(parse("--family", "whole_body", "--n", "1", "--quiet",
                       "--save", str(tmp_path)))
    campaign.run(parse("--family", "whole_body", "--n", "1", "--duration", "2.5", "--quiet",
                       "--save", str(tmp_path)))
    # None: each drawn scene's own (campaign_whole_body.run_duration); else the one asked
    assert asked == [(None, "whole_body"), (2.5, "whole_body")]


def test_a_log_resumes_its_campaign_only(monkeypatch, tmp_path, capsys):
    ran = []

    def fake_run(job):  # in this process (--workers 0): a crash is the cheapest report
        ran.append(job["index"])
        return runs._crash(job, "crash: fake")

    monkeypatch.setattr(runs, "run_one", fake_run)
    log, report = tmp_path / "runs.jsonl", tmp_path / "report.json"

    def command(*extra):
        return campaign.run(parse("--workers", "0", "--duration", "1", "--quiet", "--log",
                                  str(log), "--json", str(report), *extra))

    command("--n", "2", "--seed", "5")
    assert ran == [0, 1] and len(log.read_text().splitlines()) == 3
    command("--n", "3", "--seed", "5")  # grown: only the new run
    assert ran == [0, 1, 2]
    summary = json.loads(report.read_text())
    assert summary["runs"] == 3 and summary["runs_from_log"] == 2
    assert sum(summary["code_versions"].values()) == 3
    assert [r["seed"] for r in summary["results"]] == [run_seed(5, i) for i in range(3)]
    # a run cut off mid-write is run again
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:-1] + [lines[-1][:40]]) + "\n")
    command("--n", "3", "--seed", "5")
    assert ran == [0, 1, 2, 2]
    capsys.readouterr()
    # another campaign's log, or no log at all: refused, naming the file and the key
    assert command("--n", "3", "--seed", "6") == 2
    err = capsys.readouterr().err
    assert str(log) in err and "'seed'" in err and ran == [0, 1, 2, 2]
    log.write_text("[1, 2]\n")
    assert command("--n", "3", "--seed", "5") == 2
    assert f"{log}: line 1" in capsys.readouterr().err
