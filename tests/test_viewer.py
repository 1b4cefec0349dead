"""The 3-D viewer (quadhzd.viz.viewer, `quadhzd view`): a self-contained MeshCat page of a gait.

The page is built from the shipped walk (about a second); the browser test opens it in headless
Chromium (Playwright driving the system's browser) and checks that the scene drew: every visual
link of the robot is a mesh in the scene, and the screenshot is not blank and changes when the
robot is hidden.  Without Playwright or a Chromium the browser test is skipped, saying why,
except in CI (CI=true), where `.ci/run` installs Chromium and a missing browser fails.
"""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from quadhzd.io.gaitfile import Gait
from quadhzd.library.index import Index

from clicontract import WALK, assert_one_line_error, run, snapshot

GAITS = Path(__file__).parents[1] / "gaits"
TROT = GAITS / "vision60_trot.npz"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def walk_page():
    from quadhzd.viz import page

    return page(WALK, half_cycles=2)


def test_page_is_self_contained_with_every_link(walk_page):
    html = walk_page.html
    assert html.startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in html
    assert "<script src" not in html and "http://" not in html.split("<script>", 1)[0]
    assert len(walk_page.links) == 17  # the Vision 60 URDF's visuals: body, 4 x (hip, upper, lower, foot)
    assert "/meshcat/gait/robot/visuals/body_0" in walk_page.links
    assert walk_page.entries == ["vision60 walk, designed, 0.20 m/s"]
    assert 'srcdoc="' in walk_page._repr_html_()


def test_entry_forces_and_swing_paths():
    from quadhzd.model.robot import load_robot
    from quadhzd.viz.viewer import designed_entry

    gait = Gait.load(TROT)
    entry = designed_entry(gait, load_robot(gait.robot), half_cycles=2, fps=30)
    assert entry.q.shape == (len(entry.t), 18) and entry.t[0] == 0
    assert abs(entry.t[-1] - 2 * gait.step_period) < 1 / 30
    assert entry.forces.shape == (len(entry.t), 4, 3)
    # a trot stands on two feet: two force arrows at a time, about half the weight each
    assert set(entry.contact.sum(axis=1)) <= {2, 3, 4}
    on = entry.forces[entry.contact][:, 2]
    assert on.mean() > 0.2 * 9.81 * load_robot(gait.robot).mass
    assert entry.path_swing.any(axis=0).all()  # every foot swings in two half cycles


def test_view_command_writes_a_page_and_refuses_bad_input(tmp_path):
    before = snapshot(GAITS)
    code, out, err = run(["view", WALK, "--half-cycles", "1"], tmp_path)
    assert code == 0, err
    page = tmp_path / "vision60_walk_view.html"
    assert page.is_file() and "opens without a server" in out
    assert "MeshCat.Viewer" in page.read_text()
    code, out, err = run(["view", WALK], tmp_path)  # an existing default page
    assert_one_line_error(code, err, "-o/--output", "--force")
    code, _, err = run(["view", WALK, "-o", WALK], tmp_path)  # never over an input
    assert_one_line_error(code, err, "input")
    code, _, err = run(["view", WALK, "--controller", "nope", "-o", "x.html"], tmp_path)
    assert_one_line_error(code, err, "--controller", "pd, vc")
    code, _, err = run(["view", tmp_path / "missing.npz", "-o", "x.html"], tmp_path)
    assert_one_line_error(code, err, "missing.npz")
    code, _, err = run(["view", tmp_path, "-o", "x.html"], tmp_path)  # a folder without an index
    assert_one_line_error(code, err, "index.csv")
    code, _, err = run(["view", WALK, "--fps", "0", "-o", "x.html"], tmp_path)
    assert_one_line_error(code, err, "--fps")
    assert snapshot(GAITS) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vision60_walk_view.html"]


def _library(lib):
    """A library folder of the shipped walk and trot (copies, no solve)."""
    lib.mkdir()
    idx = Index(lib)
    for name, src in (("walk.npz", WALK), ("trot.npz", TROT)):
        shutil.copy(src, lib / name)
        gait = Gait.load(src)
        idx.put({"robot": gait.robot, "urdf_sha256": gait.urdf_sha256, "gait": gait.gait,
                 "speed": gait.meta["mean_speed"], "status": "ok", "file": name, "options_digest": "d" * 16})
    idx.save()
    return lib


def test_library_folder_gives_its_entries_to_pick_from(tmp_path):
    lib = _library(tmp_path / "lib")
    code, out, err = run(["view", lib, "--half-cycles", "1", "-o", "lib.html"], tmp_path)
    assert code == 0, err
    assert "2 entries to pick from" in out
    html = (tmp_path / "lib.html").read_text()
    assert "quadhzdPick(1)" in html and "trot 0.4 m/s" in html and "walk 0.2 m/s" in html


def test_controller_replays_a_mujoco_run(tmp_path):
    pytest.importorskip("mujoco")
    from quadhzd.model.robot import load_robot
    from quadhzd.playback import playback
    from quadhzd.viz import page

    gait = Gait.load(TROT)
    robot = load_robot(gait.robot)
    p = page(gait, robot, run=playback(gait, robot, seconds=0.5, controller="pd"))
    assert "pd in MuJoCo (survived 0.50 s)" in p.title and "no contact forces" in p.html
    code, out, err = run(["view", TROT, "--controller", "pd", "--seconds", "0.3", "-o", "pd.html"], tmp_path)
    assert code == 0 and "pd in MuJoCo" in out, err
    code, _, err = run(["view", tmp_path, "--controller", "pd", "-o", "x.html"], tmp_path)
    assert_one_line_error(code, err, "--controller", "not a library folder")


def _chromium():
    for name in (os.environ.get("QUADHZD_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        path = name and shutil.which(name)
        if path:
            return path
    return None


def _need(what, found):
    if not found:
        if os.environ.get("CI"):
            pytest.fail(f"{what} is missing in CI (.ci/run installs it)")
        pytest.skip(f"{what} is not installed (apt-get install chromium; pip install -e '.[dev]')")
    return found


def _png(data):
    from io import BytesIO

    from PIL import Image

    return np.asarray(Image.open(BytesIO(data)).convert("RGB"), dtype=int)


LINKS_DRAWN = """links => links.map(path => {
    let node = viewer.scene_tree;
    for (const name of path.split("/").filter(s => s).concat(["<object>"])) {
        node = node.children[name];
        if (node === undefined) return false;
    }
    let meshes = 0;
    node.object.traverse(o => { if (o.isMesh) meshes++; });
    return meshes > 0;
})"""


VISIBLE = "() => quadhzdEntries.map(k => viewer.scene_tree.children['meshcat'].children[k].object.visible)"


def test_page_renders_in_a_headless_browser(walk_page, tmp_path):
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    _need("playwright", sync_playwright)
    browser_path = _need("a Chromium browser", _chromium())
    from quadhzd.library import Library
    from quadhzd.viz import page

    html = walk_page.save(tmp_path / "walk.html")
    library_html = page(Library(_library(tmp_path / "lib")), half_cycles=1).save(tmp_path / "lib.html")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=browser_path, args=CHROMIUM_ARGS)
        try:
            tab = browser.new_page(viewport={"width": 800, "height": 600})
            errors = []
            tab.on("pageerror", lambda e: errors.append(str(e)))
            tab.goto(html.resolve().as_uri())
            tab.wait_for_function("() => window.viewer !== undefined && viewer.scene_tree !== undefined")
            drawn = tab.evaluate(LINKS_DRAWN, walk_page.links)
            tab.wait_for_timeout(500)
            shot = _png(tab.screenshot())
            tab.evaluate("() => { viewer.set_property(['meshcat'], 'visible', false); viewer.set_dirty(); }")
            tab.wait_for_timeout(500)
            empty = _png(tab.screenshot())
            tab.goto(library_html.resolve().as_uri())  # the entries to pick from: one shown at a time
            tab.wait_for_function("() => window.quadhzdEntries !== undefined")
            shown = [tab.evaluate(VISIBLE)]
            tab.click("text=trot 0.4 m/s")
            shown.append(tab.evaluate(VISIBLE))
        finally:
            browser.close()
    assert not errors, errors
    assert all(drawn), [p for p, d in zip(walk_page.links, drawn) if not d]
    # not blank: many colours, and the robot's pixels differ from the same view without it
    assert len(np.unique(shot.reshape(-1, 3), axis=0)) > 50
    changed = np.abs(shot - empty).sum(axis=2) > 30
    assert changed.mean() > 0.01, changed.mean()
    assert shown == [[True, False], [False, True]]


def test_public_api_results_stand_for_their_gait_and_run():
    pytest.importorskip("mujoco")
    from types import SimpleNamespace

    import quadhzd
    from quadhzd.viz import page

    gait = Gait.load(TROT)
    res = quadhzd.playback(gait, options=quadhzd.PlaybackOptions(seconds=0.3, controller="pd"))
    p = page(SimpleNamespace(gait=gait), run=res)  # an optimize/stabilize result has .gait
    assert "pd in MuJoCo (survived 0.30 s)" in p.title
