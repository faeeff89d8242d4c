"""A campaign's log (``drake-pbds campaign --log FILE``): one JSON line per
finished run, after a header line naming the campaign, so that a campaign
longer than a session, a machine's uptime or a cluster's lease resumes
where it stopped: the same command reruns only the runs not in the log,
and its report covers them all. Its ``--n`` may grow (runs 0..n-1 are the
same runs for every n).

The header holds what decides the runs (:data:`CAMPAIGN_KEYS`); a log of
another campaign is refused, naming the key. A run's results hold the
code that ran it (:func:`code_version`), and the report counts the runs
per version: a log resumed after a change of the code says so.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from drake_pbds.analysis.campaign_draws import run_seed

CAMPAIGN_KEYS = ("family", "seed", "base", "duration", "space")


class LogError(ValueError):
    """A log that is not this campaign's, or not a log."""


def code_version() -> str:
    """The git commit of the drake_pbds sources (``+changes`` when they
    differ from it), else the installed package's version."""
    from importlib.metadata import PackageNotFoundError, version

    root = Path(__file__).resolve().parents[2]
    try:
        git = ["git", "-C", str(root)]
        head = subprocess.run(git + ["rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode == 0:
            changed = subprocess.run(git + ["status", "--porcelain", "--", "drake_pbds"],
                                     capture_output=True, text=True, timeout=10).stdout.strip()
            return head.stdout.strip() + ("+changes" if changed else "")
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return f"drake_pbds {version('drake_pbds')}"
    except PackageNotFoundError:
        return "unknown"


def _header_line(path: Path, line: str) -> dict:
    try:
        header = json.loads(line)["campaign"]
        if not isinstance(header, dict):
            raise TypeError
        return header
    except (json.JSONDecodeError, KeyError, TypeError):
        raise LogError(f"{path}: line 1: not a campaign log's header "
                       "({\"campaign\": {...}})") from None


def _run_line(path: Path, k: int, line: str, seed: int) -> dict:
    try:
        run = json.loads(line)
        index = run["index"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise LogError(f"{path}: line {k}: not a run's results") from None
    if run.get("seed") != run_seed(seed, index):
        raise LogError(f"{path}: line {k}: key 'seed' is {run.get('seed')!r}, not run "
                       f"{index}'s of the campaign's seed {seed}")
    return run


def open_log(path: Path, campaign: dict) -> dict[int, dict]:
    """The runs already in the log at ``path`` by index (a new log with
    ``campaign``'s header if there is none). A last line cut off mid-write
    (the process was killed) is dropped."""
    if not path.exists() or not path.read_text().strip():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"campaign": campaign}) + "\n")
        return {}
    lines = path.read_text().splitlines()
    header = _header_line(path, lines[0])
    for key in CAMPAIGN_KEYS:
        if header.get(key) != campaign.get(key):
            raise LogError(f"{path}: key '{key}' is {header.get(key)!r}, this campaign's is "
                           f"{campaign.get(key)!r} (a log resumes its own campaign only)")
    runs, kept = {}, [lines[0]]
    for k, line in enumerate(lines[1:], 2):
        try:
            run = _run_line(path, k, line, campaign["seed"])
        except LogError:
            if k == len(lines) and not line.rstrip().endswith("}"):
                break  # cut off mid-write
            raise
        runs[run["index"]] = run
        kept.append(line)
    if len(kept) < len(lines):
        path.write_text("\n".join(kept) + "\n")
    return runs


def append_run(path: Path, result: dict) -> None:
    """Add one finished run to the log."""
    with path.open("a") as f:
        f.write(json.dumps(result) + "\n")
