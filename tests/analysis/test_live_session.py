"""A live session driven through its page in headless Chromium, as a person
drives it: `drake-pbds simulate --interactive` runs in a subprocess, the
page moves the goal's slider, the goal's marker follows, the robot's tool
point (read from the page's own link poses) reaches the new goal, and the
page's Stop button ends the process with exit 0, leaving the session's
scenario with the new goal."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.analysis import visualization as vis
from drake_pbds.analysis.interactive import GOAL_PREFIX, STOP, live_targets
from drake_pbds.scenario.config import load_scenario

from headless_browser import (JS_POSITIONS, JS_TOOL_POINT, PAGE_LOAD_MS, browser,  # noqa: F401
                              click_control, needs_browser, set_number)

ROOT = Path(__file__).resolve().parents[2]
MOVING = ROOT / "diagrams" / "iiwa_moving_obstacles.yaml"
SHARED_MODELS = ROOT.parent / "shared" / "drake_models"
LINK_7 = "/drake/visualizer/iiwa14/iiwa_link_7"
TOOL_OFFSET = [0.0, 0.0, 0.1]  # the scene's tool point in link 7 (robot.tool_offset's default)
GOAL = f"{vis.PREFIX}/goal"
MOVE_Y = -0.15     # m: the slider moves the goal this far along y (a free, reachable goal)
REACHED = 5e-3     # m: the tool point within this of the new goal
# Wall-clock bounds on a loaded CI machine (software WebGL shares its two cores
# with the simulation): a good session ends long before them
GOAL_SEEN_S, REACH_S, EXIT_S = 60.0, 180.0, 120.0
SMALL_PAGE = {"width": 480, "height": 300}  # less for SwiftShader to draw


def _session(out: Path) -> tuple[subprocess.Popen, str]:
    """`drake-pbds simulate MOVING --interactive` started; its Meshcat URL."""
    env = dict(os.environ)
    if not env.get("DRAKE_PBDS_MODELS_DIR") and SHARED_MODELS.is_dir():
        env["DRAKE_PBDS_MODELS_DIR"] = str(SHARED_MODELS)
    proc = subprocess.Popen([sys.executable, "-m", "drake_pbds.commands.cli", "simulate", str(MOVING),
                             "--interactive", "--duration", "600", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=(out.parent / "stderr.txt").open("w"),
                            text=True, env=env)  # stderr to a file: a full pipe would block it
    line = proc.stdout.readline()  # the first line names the page
    found = re.search(r"Meshcat: (http://\S+)", line)
    if not found:
        proc.kill()
        proc.communicate()
        pytest.fail(f"no Meshcat URL in {line!r}: {(out.parent / 'stderr.txt').read_text()[-2000:]}")
    return proc, found.group(1)


def _wait_for(page, what: str, bound_s: float, done) -> np.ndarray:
    """Poll ``done()`` (None, or the value that ends the wait) for up to
    ``bound_s`` s of wall time; fails with ``what`` and the last value."""
    end, last = time.monotonic() + bound_s, None
    while time.monotonic() < end:
        last = done()
        if last is not None:
            return last
        page.wait_for_timeout(250)
    pytest.fail(f"{what} within {bound_s:.0f} s")


@pytest.mark.slow
@needs_browser
def test_the_page_moves_the_goal_the_robot_follows_and_stop_ends_the_session(browser, tmp_path):
    start = live_targets(load_scenario(MOVING), str(MOVING)).goal
    target = start + [0.0, MOVE_Y, 0.0]
    proc, url = _session(tmp_path / "out")
    page = browser.new_page()
    try:
        page.set_viewport_size(SMALL_PAGE)
        page.set_default_timeout(PAGE_LOAD_MS)  # a loaded machine took over 30 s for a click
        page.goto(url, timeout=PAGE_LOAD_MS)
        page.wait_for_function("() => typeof viewer !== 'undefined' && "
                               "viewer.scene.getObjectByName('drake_pbds')", timeout=PAGE_LOAD_MS)
        goal = lambda: np.array(page.evaluate(JS_POSITIONS, [GOAL])[0] or np.nan, float)  # noqa: E731
        assert np.allclose(goal(), start, atol=1e-9)
        assert set_number(page, f"{GOAL_PREFIX}_y", target[1]), "the page has no goal_y slider"
        _wait_for(page, "the goal's marker did not move to the slider's value", GOAL_SEEN_S,
                  lambda: True if np.allclose(goal(), target, atol=1e-9) else None)

        def reached():
            tool = np.array(page.evaluate(JS_TOOL_POINT, [LINK_7, TOOL_OFFSET]), float)
            return tool if np.linalg.norm(tool - target) < REACHED else None

        _wait_for(page, f"the page's tool point did not come within {REACHED * 1e3:g} mm of "
                  f"the new goal", REACH_S, reached)
        click_control(page, STOP)
        out = proc.communicate(timeout=EXIT_S)[0]
    finally:
        page.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, (tmp_path / "stderr.txt").read_text()[-2000:]
    assert "session: ended by stop" in out, out
    saved = live_targets(load_scenario(tmp_path / "out" / "session.yaml"))
    assert np.allclose(saved.goal, target, atol=1e-9)
