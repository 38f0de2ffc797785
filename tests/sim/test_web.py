"""The browser view of the fold (``dr-qp fold --web``), end to end in a real headless Chromium.

The browser is Debian's ``chromium`` (``/usr/bin/chromium``) driven by Playwright; the test skips
where it is missing.  The interactive run is served from a thread of this process, so the test
reads the user's gripper from the simulation itself (its pybullet pose, as published to the
viewer) after dragging the gizmo with the mouse.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser", reason="the web extra (viser) is not installed: pip install -e '.[web]'")

from dr_qp_cli import main  # noqa: E402
from dr_qp_sim.experiment import FoldConfig  # noqa: E402
from dr_qp_sim.web import HEADLESS_CHROMIUM, HEADLESS_CHROMIUM_ARGS, Camera, check_port  # noqa: E402

import dr_qp  # noqa: E402

CHROMIUM = Path(HEADLESS_CHROMIUM)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for(predicate, timeout: float = 60.0, what: str = "condition") -> None:
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _page_answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2) as r:
            return r.status == 200 and b"<html" in r.read().lower()
    except OSError:
        return False


# ------------------------------------------------------------------ bad arguments


def test_a_port_in_use_is_one_line_and_exit_status_2(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code = main(["fold", "--web", "--port", str(port), "--nodes", "7", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "--port" in err and str(port) in err and "in use" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--web", "--port", "70000"], "--port"),
        (["--port", "9000"], "--web"),
        (["--host", "0.0.0.0"], "--web"),
        (["--web", "--gui"], "--gui"),
    ],
    ids=["port out of range", "port without web", "host without web", "web and gui"],
)
def test_a_bad_web_option_is_one_line_and_exit_status_2(argv, named, tmp_path, capsys):
    assert main(["fold", *argv, "--nodes", "7", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err


def test_check_port_names_the_argument_and_what_came_in():
    with pytest.raises(dr_qp.InvalidInputError, match=r"--port: expected a TCP port 0 to 65535.*-1"):
        check_port("127.0.0.1", -1)


def test_the_camera_projects_its_look_at_point_to_the_centre_and_up_to_the_top():
    cam = Camera(position=(0.0, -1.0, 0.5), look_at=(0.0, 0.0, 0.5))
    assert cam.project((0.0, 0.0, 0.5), 800, 600) == pytest.approx((400.0, 300.0))
    u, v = cam.project((0.1, 0.0, 0.6), 800, 600)
    assert u > 400 and v < 300  # +x to the right, +z up on the screen


# ------------------------------------------------------------------ the command line, for real


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dr_qp_cli", *argv],
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


def _pump(stream, seen: bytearray) -> threading.Thread:
    def read() -> None:
        while chunk := stream.read(1):
            seen.extend(chunk)

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_scripted_web_fold_serves_the_page_writes_its_outputs_and_ends_on_ctrl_c_or_sigterm(signum, tmp_path):
    port, out = _free_port(), tmp_path / "fold"
    proc = _start(["fold", "--web", "--port", str(port), "--nodes", "7", "--no-gif", "--quiet", "--out", str(out)])
    seen = bytearray()
    _pump(proc.stdout, seen)
    try:
        _wait_for(lambda: _page_answers(f"http://127.0.0.1:{port}/"), what="the page")
        _wait_for(lambda: b"until Ctrl-C" in seen, timeout=120, what="the end of the fold")
        assert _page_answers(f"http://127.0.0.1:{port}/")  # still up after the fold
    finally:
        os.killpg(os.getpgid(proc.pid), signum)
        code = proc.wait(timeout=30)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["nodes"] == 7 and metrics["success_checks"]["completed"]
    assert code == (0 if metrics["success"] else 3)  # the fold's own status, not the signal's
    assert (out / "fold.png").exists()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_during_a_scripted_web_fold_is_130_and_keeps_the_previous_outputs(signum, tmp_path):
    port, out = _free_port(), tmp_path / "fold"
    out.mkdir()
    (out / "metrics.json").write_text('{"a": "good run"}')
    proc = _start(["fold", "--web", "--port", str(port), "--nodes", "9", "--no-gif", "--out", str(out)])
    seen = bytearray()
    _pump(proc.stderr, seen)
    try:
        _wait_for(lambda: b"%" in seen, what="the progress bar")  # the fold is running
    finally:
        os.killpg(os.getpgid(proc.pid), signum)
        code = proc.wait(timeout=30)
    assert code == 130 and b"interrupted" in seen
    assert (out / "metrics.json").read_text() == '{"a": "good run"}'
    assert json.loads((tmp_path / "fold.incomplete-metrics.json").read_text())["nodes"] == 9


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_ends_a_web_interactive_run_with_130_and_its_metrics(signum, tmp_path):
    port, out = _free_port(), tmp_path / "run"
    proc = _start(["fold", "--web", "--interactive", "--port", str(port), "--nodes", "7", "--out", str(out)])
    seen = bytearray()
    _pump(proc.stdout, seen)
    try:
        _wait_for(lambda: b"you are the user" in seen, what="the interactive run")
        assert _page_answers(f"http://127.0.0.1:{port}/")
    finally:
        os.killpg(os.getpgid(proc.pid), signum)
        code = proc.wait(timeout=30)
    assert code == 130
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interactive"] and metrics["web"] and metrics["viewer_updates"] >= 1


def test_the_pages_last_state_is_the_folds_end():
    from dr_qp_sim.web import run_web_fold

    cfg = FoldConfig(nodes=5, phase_time=1.0, gif=False)
    result, viewer = run_web_fold(cfg, None, port=0, progress=False)
    try:
        end = result.metrics["sim_time_s"]
        _wait_for(lambda: viewer.status_time == end, timeout=10, what="the status line to show the end")
        state = viewer.latest()
        assert state.t == end == pytest.approx(5.5)
        assert np.array_equal(state.positions, np.asarray(result.positions, dtype=np.float32))
        assert viewer._handles["status"].content.startswith(f"t = {end:.2f} s, phase `display`")
        assert np.array_equal(viewer._handles["cloth"].vertices, state.positions)  # what the page was sent
    finally:
        viewer.close()


# ------------------------------------------------------------------ a real browser


def _canvas_colours(png: bytes) -> tuple[int, float]:
    """Distinct colours and the pixel standard deviation of a screenshot."""
    import io

    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int64).reshape(-1, 3)
    codes = (pixels[:, 0] << 16) | (pixels[:, 1] << 8) | pixels[:, 2]
    return len(np.unique(codes)), float(pixels.std())


@pytest.fixture
def web_run(tmp_path):
    """An interactive web fold (7 x 7) served from a thread, with a frontal camera; stopped after the test.

    Skips, saying why, where the browser or playwright is missing.
    """
    from dr_qp_sim.web import run_web_interactive

    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: install Debian's chromium package (apt-get install chromium)")
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
    cfg = FoldConfig(nodes=7)
    top, side = 1.0, cfg.side
    camera = Camera(position=(0.0, -1.2, top - side / 2), look_at=(0.0, 0.0, top - side / 2))
    ready: dict = {}
    up = threading.Event()
    stop = threading.Event()
    port = _free_port()

    def on_ready(viewer, scene, user) -> None:
        ready.update(viewer=viewer, scene=scene, user=user)
        up.set()

    errors: list[BaseException] = []

    def run() -> None:
        try:
            run_web_interactive(cfg, tmp_path / "run", port=port, stop=stop, on_ready=on_ready, camera=camera)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)
            up.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    assert up.wait(60) and not errors, errors
    ready.update(camera=camera, url=f"http://127.0.0.1:{port}/", out=tmp_path / "run")
    yield ready
    stop.set()
    thread.join(timeout=30)
    assert not thread.is_alive() and not errors, errors


def test_the_page_shows_the_cloth_and_a_mouse_drag_of_the_gizmo_moves_the_users_gripper(web_run):
    from playwright import sync_api

    viewer, scene, camera = web_run["viewer"], web_run["scene"], web_run["camera"]
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=list(HEADLESS_CHROMIUM_ARGS))
        try:
            page = browser.new_page(viewport={"width": 800, "height": 600})
            page.goto(web_run["url"])
            canvas = page.locator("canvas").first
            canvas.wait_for(timeout=30_000)
            # the scene arrives over the websocket after the page: wait until it is drawn
            shot: dict = {}

            def drawn() -> bool:
                shot["png"] = canvas.screenshot()
                return _canvas_colours(shot["png"])[0] > 200

            _wait_for(drawn, timeout=30, what="the scene to be drawn")
            colours, spread = _canvas_colours(shot["png"])
            assert colours > 200 and spread > 10.0  # not blank: cloth, grippers, plane, gizmos

            # drag the x arrow of user gripper A's gizmo 100 px to the right
            box = canvas.bounding_box()
            start = scene.user[0].simulator_pose()[:3]
            handle = start + np.array([0.85 * 0.3 * scene.spec.side, 0.0, 0.0])  # on the arrow, clear of the rings
            u, v = camera.project(handle, box["width"], box["height"])
            x0, y0 = box["x"] + u, box["y"] + v
            if os.environ.get("DR_QP_WEB_DEBUG"):
                page.screenshot(path=os.environ["DR_QP_WEB_DEBUG"])
                print("handle at", x0, y0, box)
            page.mouse.move(x0, y0)
            page.mouse.down()
            for k in range(1, 21):
                page.mouse.move(x0 + 5 * k, y0)
                page.wait_for_timeout(20)
            page.mouse.up()

            def moved() -> bool:
                state = viewer.latest()
                return state is not None and state.poses[0][0] - start[0] > 0.03

            _wait_for(moved, timeout=20, what="user gripper A to follow the gizmo")
            _wait_for(lambda: abs(web_run["user"].targets[0][0] - viewer.latest().poses[0][0]) < 1e-6, timeout=20)
            end = viewer.latest().poses[0][:3]
            assert end[0] - start[0] == pytest.approx(100 / _pixels_per_metre(camera, start), rel=0.3)
            assert abs(end[1] - start[1]) < 0.005 and abs(end[2] - start[2]) < 0.005  # along x only
            assert scene.user[1].simulator_pose()[0] == pytest.approx(-0.5 * scene.spec.side, abs=1e-6)  # B stays

            # the button releases A's grasp
            assert scene.user[0].is_grasping
            page.get_by_role("button", name="A: grasp / release").click()
            _wait_for(lambda: not viewer.latest().grasping[0], timeout=20, what="A to release")
            assert viewer.latest().grasping[1]  # B still holds its corner
        finally:
            browser.close()


def _pixels_per_metre(camera: Camera, point) -> float:
    """Screen pixels per metre along +x at ``point`` on an 800 x 600 canvas."""
    a = camera.project(point, 800, 600)[0]
    b = camera.project(np.asarray(point) + [0.01, 0.0, 0.0], 800, 600)[0]
    return (b - a) / 0.01
