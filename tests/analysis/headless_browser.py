"""Headless Chromium for the browser tests (test_browser.py, the live
session's test_live_session.py): Debian's ``chromium`` driven by the
``playwright`` package through ``executable_path`` (no browser download),
WebGL by SwiftShader; and the JavaScript that reads Meshcat's viewer."""

from __future__ import annotations

import shutil

import pytest

CHROMIUM = next(filter(None, map(shutil.which, ("chromium", "chromium-browser"))), None)
# SwiftShader: WebGL without a GPU; the rest keeps the browser off the network
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run",
                  "--disable-quic"]
VIEWPORT = {"width": 960, "height": 600}  # the 16:10 page the camera is framed for
# Loading a recording (megabytes of inline meshes) and replaying it takes
# seconds on a loaded CI machine: generous bounds, since a good page settles
# as soon as it can and only a broken one waits them out.
PAGE_LOAD_MS = 120_000

needs_browser = pytest.mark.skipif(CHROMIUM is None,
                                   reason="no Chromium on PATH (apt-get install chromium)")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """Headless Chromium with a fresh profile, as a playwright context
    (every test that takes it skips without Chromium, marked or not)."""
    if CHROMIUM is None:
        pytest.skip("no Chromium on PATH (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright is not installed (pip install playwright)")
    with sync_api.sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            tmp_path_factory.mktemp("chromium-profile"), executable_path=CHROMIUM,
            args=CHROMIUM_FLAGS, headless=True, viewport=VIEWPORT)
        # every action too (a click waits for the element to be stable: on a
        # machine with both cores busy SwiftShader's frames took over 30 s)
        context.set_default_timeout(PAGE_LOAD_MS)
        yield context
        context.close()


# -- the page: Meshcat's viewer object ------------------------------------------------
# The scene object at a Meshcat path (null if there is none: the viewer's
# own scene_tree.find would create it)
JS_FIND = """
    function find(path) {
      let o = viewer.scene;
      for (const name of path.split('/').filter(Boolean)) {
        o = o && o.children.find(c => c.name === name);
      }
      return o || null;
    }
"""
# per path: null when it is shown with at least one non-empty mesh, else why not
JS_SHOWN = "(paths) => {" + JS_FIND + """
      const out = {};
      for (const path of paths) {
        const o = find(path);
        let shown = !!o;
        for (let x = o; x; x = x.parent) shown = shown && x.visible;
        let meshes = 0;
        if (o) o.traverseVisible(x => {
          const p = x.isMesh && x.geometry.getAttribute('position');
          if (p && p.count > 0) meshes++;
        });
        out[path] = !o ? 'missing' : !shown ? 'hidden' : meshes ? null : 'no mesh';
      }
      return out;
    }"""
# Positions are read in the viewer's scene's own frame, which is Drake's
# world frame (the scene turns it to three.js's y-up world).
# The world positions of paths:
JS_POSITIONS = "(paths) => {" + JS_FIND + """
      return paths.map(path => {
        const o = find(path);
        if (!o) return null;
        const p = o.getWorldPosition(new MeshCat.THREE.Vector3());
        return viewer.scene.worldToLocal(p).toArray();
      });
    }"""
# [path, offset]: the world position of the point at offset in the frame at path
JS_TOOL_POINT = "([path, offset]) => {" + JS_FIND + """
      const o = find(path);
      if (!o) return null;
      const p = o.localToWorld(new MeshCat.THREE.Vector3(...offset));
      return viewer.scene.worldToLocal(p).toArray();
    }"""


# -- the page's controls panel (dat.GUI), used as a person would ----------------------
def open_controls(page) -> None:
    panel = page.locator(".dg.main .close-button")
    if panel.inner_text() == "Open Controls":
        panel.click()


def set_number(page, name: str, value: float) -> bool:
    """Type ``value`` into the number box (or slider's box) called ``name``
    and press Enter; False if the panel has no such control."""
    open_controls(page)
    box = page.locator(f'li.cr.number:has(> div > span.property-name:text-is("{name}")) input')
    if not box.count():
        return False
    box.fill(f"{value:g}")
    box.press("Enter")
    return True


def click_control(page, name: str) -> None:
    open_controls(page)
    button = page.locator(f'li.cr.function:has(span.property-name:text-is("{name}"))')
    if not button.count():
        raise AssertionError(f"the controls have no {name!r} button")
    button.click()
