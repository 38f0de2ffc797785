"""The fold in a web browser: a live 3D view, and a person as the user, through viser.

``dr-qp fold --web`` serves the page at ``http://127.0.0.1:PORT/`` (``--host`` widens it) with
the cloth, the grippers (autonomous blue, user grey; darker while grasping), the obstacles and
the symmetry plane.  The simulation publishes its state every control tick
(:meth:`WebViewer.publish`, a copy under a lock); a thread of the viewer sends the newest state
to the browser at a fixed rate (:data:`DEFAULT_RATE_HZ`), so rendering never waits on the
simulation nor the simulation on the browser.

With ``--interactive`` the user's grippers carry transform gizmos: dragging one sets that
gripper's target pose, which the gripper follows at the user's speed limit (the paper's user
with a mouse), and buttons grasp and release.  The autonomous grippers are driven by dr_qp as in
the scripted run (:func:`dr_qp_sim.interactive.control_tick`).

Needs the ``web`` extra (``pip install -e ".[web]"``).
"""

from __future__ import annotations

import errno
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

import dr_qp

from .cloth import ClothSpec, grid_faces, grid_points
from .config import FoldConfig
from .experiment import FoldResult, run_fold
from .grippers import Gripper, move_towards
from .interactive import InteractiveScene, build_scene, control_tick, write_interactive_metrics
from .web_camera import Camera, fold_camera

__all__ = [
    "DEFAULT_RATE_HZ",
    "HEADLESS_CHROMIUM",
    "HEADLESS_CHROMIUM_ARGS",
    "BrowserUser",
    "Camera",
    "WebViewer",
    "check_port",
    "fold_camera",
    "run_web_fold",
    "run_web_interactive",
]

#: How often the viewer's thread sends the newest state to the browser, Hz.
DEFAULT_RATE_HZ = 30.0

#: Debian's Chromium, which the browser test and ``docs/measure_web.py`` drive headless.
HEADLESS_CHROMIUM = "/usr/bin/chromium"
#: Its flags for a headless machine on a closed network: without the background-networking
#: ones, Chromium's own connections are refused many at a time.
HEADLESS_CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

CLOTH_RGB = (214, 170, 110)
USER_RGB = (160, 160, 160)
USER_GRASPING_RGB = (90, 90, 90)
AUTONOMOUS_RGB = (60, 110, 230)
AUTONOMOUS_GRASPING_RGB = (20, 50, 160)
OBSTACLE_RGB = (217, 115, 51)
PLANE_RGB = (120, 200, 140)


def check_port(host: str, port: int) -> None:
    """Raise :class:`dr_qp.InvalidInputError` unless ``host:port`` can be listened on.

    viser moves silently to the next free port when its port is taken; the fold's viewer must be
    where the person was told it is, so the port is tried first.

    Args:
        host: address to bind, e.g. ``"127.0.0.1"``.
        port: TCP port, 0 to 65535 (0: any free port).
    """
    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise dr_qp.InvalidInputError("--port", "a TCP port 0 to 65535 (0: any free port)", repr(port))
    try:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
            # as the server binds: a port left in TIME_WAIT by a previous run is free, a listening one is not
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((host, port))
    except OSError as exc:
        why = "in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
        raise dr_qp.InvalidInputError(
            "--port", f"a free TCP port on {host}", f"{port}, which cannot be listened on ({why})"
        ) from None


@dataclass
class _State:
    """What the simulation published last: simulated time, phase, nodes, gripper poses and grasps."""

    t: float
    phase: str
    positions: np.ndarray
    poses: np.ndarray  # (G, 7) [x, y, z, qx, qy, qz, qw], user grippers first
    grasping: tuple[bool, ...]


def _wxyz(pose: np.ndarray) -> np.ndarray:
    """viser's ``(w, x, y, z)`` of a pose's ``(x, y, z, w)`` quaternion."""
    return np.array([pose[6], pose[3], pose[4], pose[5]])


class WebViewer:
    """A viser server showing a fold; the simulation calls :meth:`publish`, a thread renders.

    Args:
        spec: the cloth's spec (its mesh is the grid's triangles).
        host: address to listen on.  port: TCP port (0: any free port).
        obstacles: the obstacles to show (``dr_qp.Sphere``, ``dr_qp.Box``; others are skipped).
        rate_hz: how often the newest state is sent to the browser.
        camera: the initial camera (default :func:`fold_camera`).

    Raises:
        dr_qp.InvalidInputError: the port cannot be listened on.
    """

    def __init__(
        self,
        spec: ClothSpec,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        obstacles: tuple[Any, ...] = (),
        rate_hz: float = DEFAULT_RATE_HZ,
        camera: Camera | None = None,
    ) -> None:
        check_port(host, port)
        self.spec, self.rate_hz = spec, float(rate_hz)
        self.camera = camera or fold_camera(spec)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if port and self.server.get_port() != port:  # taken between the check and the bind
            self.server.stop()
            raise dr_qp.InvalidInputError("--port", f"a free TCP port on {host}", f"{port}, taken meanwhile")
        self._lock = threading.Lock()
        self._latest: _State | None = None
        self._version = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._handles: dict[str, Any] = {}
        self._grippers: list[Any] = []
        self._shown_grasp: tuple[bool, ...] = ()
        self.updates = 0  #: states sent to the browser
        self.status_time = 0.0  #: the simulated time the status line shows, s
        self._first: float | None = None
        self._last: float | None = None
        self._set_camera()
        self._add_static(obstacles)

    @property
    def url(self) -> str:
        """The page's address, ``http://host:port/``."""
        return f"http://{self.server.get_host()}:{self.server.get_port()}/"

    def _set_camera(self) -> None:
        self.server.scene.set_up_direction("+z")
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up, cam.fov = (
            self.camera.position,
            self.camera.look_at,
            self.camera.up,
            self.camera.fov,
        )

    def _add_static(self, obstacles: tuple[Any, ...]) -> None:
        """The cloth at rest, the symmetry plane x = 0, the obstacles and the status line."""
        spec, scene = self.spec, self.server.scene
        rest = grid_points(spec.n, spec.side, spec.top).astype(np.float32)
        faces = grid_faces(spec.n, spec.diagonals).astype(np.uint32)
        self._handles["cloth"] = scene.add_mesh_simple(
            "/cloth", rest, faces, color=CLOTH_RGB, side="double", cast_shadow=False, receive_shadow=False
        )
        size = 1.2 * spec.side
        scene.add_box(
            "/symmetry_plane",
            color=PLANE_RGB,
            dimensions=(0.001, size, size),
            opacity=0.2,
            position=(0.0, 0.0, spec.top - 0.5 * spec.side),
            cast_shadow=False,
            receive_shadow=False,
        )
        for k, ob in enumerate(obstacles):
            kind, name = type(ob).__name__, f"/obstacles/{k}"
            pose = {"position": tuple(ob.position), "wxyz": _wxyz(np.array([0, 0, 0, *ob.quaternion]))}
            if kind == "Sphere":
                scene.add_icosphere(name, radius=float(ob.radius), color=OBSTACLE_RGB, opacity=0.8, **pose)
            elif kind == "Box":
                scene.add_box(name, color=OBSTACLE_RGB, dimensions=tuple(2 * np.asarray(ob.half_extents)), **pose)
        self._handles["status"] = self.server.gui.add_markdown("t = 0.00 s")

    def add_grippers(self, user: list[Gripper], robot: list[Gripper]) -> None:
        """Boxes for the grippers (user grey, autonomous blue), in the order of :meth:`publish`."""
        for g in (*user, *robot):
            colour = USER_RGB if g.role == "user" else AUTONOMOUS_RGB
            pose = g.pose
            h = self.server.scene.add_box(
                f"/grippers/{g.name}",
                color=colour,
                dimensions=tuple(2.0 * g.half_extents),
                position=tuple(pose[:3]),
                wxyz=_wxyz(pose),
            )
            self._grippers.append((h, g.role))
        self._shown_grasp = ()

    def publish(self, t: float, phase: str, positions: np.ndarray, grippers: list[Gripper]) -> None:
        """Hand the viewer the newest state (cheap: a copy under a lock; the thread sends it).

        Args:
            t: simulated time, s.
            phase: the phase's name.
            positions: (N, 3) node positions, m.
            grippers: the grippers of :meth:`add_grippers`, in its order; their poses are read
                from pybullet (:meth:`dr_qp_sim.grippers.Gripper.simulator_pose`).
        """
        state = _State(
            float(t),
            phase,
            np.array(positions, dtype=np.float32),
            np.stack([g.simulator_pose() for g in grippers]),
            tuple(g.is_grasping for g in grippers),
        )
        with self._lock:
            self._latest, self._version = state, self._version + 1

    def latest(self) -> _State | None:
        """The state published last (None before the first)."""
        with self._lock:
            return self._latest

    def observer(self) -> Callable[[float, str, np.ndarray, list[Gripper], list[Gripper]], None]:
        """A :data:`dr_qp_sim.experiment.Observer` for :func:`dr_qp_sim.experiment.run_fold`."""

        def observe(t: float, phase: str, x: np.ndarray, user: list[Gripper], robot: list[Gripper]) -> None:
            if not self._grippers:
                self.add_grippers(user, robot)
                self.start()
            self.publish(t, phase, x, [*user, *robot])

        return observe

    def start(self) -> None:
        """Start the thread that sends the newest state at ``rate_hz``."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._render_loop, name="dr-qp-web", daemon=True)
            self._thread.start()

    def _render_loop(self) -> None:
        period, sent = 1.0 / self.rate_hz, 0
        next_time = time.perf_counter()
        while not self._stop.is_set():
            with self._lock:
                state, version = self._latest, self._version
            if state is not None and version != sent:
                self._send(state)
                sent = version
            elif state is not None and self.status_time != state.t:  # nothing newer: the status shows the last state
                self._set_status(state)
            next_time += period
            self._stop.wait(max(0.0, next_time - time.perf_counter()))

    def _send(self, state: _State) -> None:
        """Update the browser's cloth, grippers and status line to ``state``."""
        with self.server.atomic():
            self._handles["cloth"].vertices = state.positions
            for (h, _), pose in zip(self._grippers, state.poses):
                h.position, h.wxyz = pose[:3], _wxyz(pose)
            if state.grasping != self._shown_grasp:
                for (h, role), grasping in zip(self._grippers, state.grasping):
                    h.color = {
                        ("user", False): USER_RGB,
                        ("user", True): USER_GRASPING_RGB,
                        ("autonomous", False): AUTONOMOUS_RGB,
                        ("autonomous", True): AUTONOMOUS_GRASPING_RGB,
                    }[role, grasping]
                self._shown_grasp = state.grasping
            if self.updates % 10 == 0:  # the status line's text costs a message of its own
                self._set_status(state)
        now = time.perf_counter()
        self._first = now if self._first is None else self._first
        self._last = now
        self.updates += 1

    def _set_status(self, state: _State) -> None:
        """The status line: the state's time and phase (kept in :attr:`status_time`)."""
        self._handles["status"].content = f"t = {state.t:.2f} s, phase `{state.phase}`"
        self.status_time = state.t

    def rate(self) -> float | None:
        """Measured rate of the updates sent to the browser, Hz (None before two updates)."""
        if self._first is None or self._last is None or self.updates < 2 or self._last <= self._first:
            return None
        return (self.updates - 1) / (self._last - self._first)

    def close(self) -> None:
        """Stop the thread and the server (safe to call twice)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if not getattr(self, "_closed", False):
            self._closed = True
            self.server.stop()


def _obstacles(cfg: FoldConfig, spec: ClothSpec) -> tuple[Any, ...]:
    """The obstacles of the run's scenario."""
    from .scenarios import load_scenario

    return load_scenario(cfg.scenario).obstacles(cfg, spec)


def run_web_fold(
    cfg: FoldConfig,
    out: Path | None,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    progress: bool = True,
    **kwargs: Any,
) -> tuple[FoldResult, WebViewer]:
    """The scripted fold (:func:`dr_qp_sim.experiment.run_fold`) shown live in the browser.

    Args:
        cfg: the run's configuration.
        out: output folder (as ``run_fold``).
        host: the address the page is served on.
        port: its TCP port (0: any free port).
        progress: show a progress bar.
        **kwargs: further arguments of ``run_fold``.

    Returns:
        The fold's result and the viewer, still serving (close it with :meth:`WebViewer.close`).
        If the run raises, the viewer is closed first.
    """
    spec = cfg.cloth_spec()
    viewer = WebViewer(spec, host=host, port=port, obstacles=_obstacles(cfg, spec))
    print(f"dr-qp fold: viewer at {viewer.url}", flush=True)
    try:
        result = run_fold(cfg, out, progress=progress, observer=viewer.observer(), **kwargs)
    except BaseException:
        viewer.close()
        raise
    return result, viewer


class BrowserUser:
    """The user's grippers driven from the browser: gizmos set targets, buttons grasp and release.

    The viser callbacks (its thread) only record what the person asked for; :meth:`apply`
    (the simulation's thread) carries it out, so pybullet is called from one thread only.

    Args:
        viewer: the viewer.  scene: the interactive scene.  cfg: the run's configuration
            (``user_speed``: the grippers follow their targets at twice it, as the scripted user).
    """

    def __init__(self, viewer: WebViewer, scene: InteractiveScene, cfg: FoldConfig) -> None:
        self.scene, self.cfg = scene, cfg
        self._lock = threading.Lock()
        self.targets = [g.pose for g in scene.user]
        self._toggles: queue.SimpleQueue[int] = queue.SimpleQueue()
        self.gizmos = []
        for i, g in enumerate(scene.user):
            gizmo = viewer.server.scene.add_transform_controls(
                f"/targets/{g.name}",
                scale=0.3 * scene.spec.side,
                depth_test=False,
                position=tuple(g.position),
                wxyz=_wxyz(g.pose),
            )
            gizmo.on_update(lambda event, i=i: self._set_target(i, event.target))
            self.gizmos.append(gizmo)
            button = viewer.server.gui.add_button(f"{g.name}: grasp / release")
            button.on_click(lambda _, i=i: self._toggles.put(i))

    def _set_target(self, i: int, gizmo: Any) -> None:
        w, x, y, z = (float(v) for v in gizmo.wxyz)
        with self._lock:
            self.targets[i] = np.array([*gizmo.position, x, y, z, w], dtype=np.float64)

    def toggle(self, i: int) -> None:
        """Ask for user gripper ``i`` to grasp (within ``cfg.grasp_radius``) or release."""
        self._toggles.put(i)

    def apply(self) -> None:
        """Carry out the grasps and releases asked for since the last call (simulation thread)."""
        while not self._toggles.empty():
            self.scene.toggle_grasp(self._toggles.get(), self.cfg.grasp_radius)

    def move(self, dt: float) -> None:
        """One simulator step of the user grippers towards their targets."""
        with self._lock:
            targets = [t.copy() for t in self.targets]
        for g, target in zip(self.scene.user, targets):
            move_towards(g, target, 2.0 * self.cfg.user_speed, dt)


def run_web_interactive(
    cfg: FoldConfig,
    out: Path,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    stop: threading.Event | None = None,
    on_ready: Callable[[WebViewer, InteractiveScene, BrowserUser], None] | None = None,
    camera: Camera | None = None,
) -> int:
    """The fold with the user in the browser, in real time (or as fast as the cloth allows), until Ctrl-C or ``stop``.

    Writes ``out/metrics.json`` (the interactive metrics, with the viewer's measured update
    rate) however the run ends; a Ctrl-C is raised on after that.

    Args:
        cfg: the run's configuration.
        out: output folder.
        host: the address the page is served on.
        port: its TCP port (0: any free port).
        stop: ends the run when set (tests; the command line ends it with Ctrl-C).
        on_ready: called once the scene and the page are up (tests use it to reach both).
        camera: the viewer's initial camera (default :func:`fold_camera`).

    Returns:
        Process exit status (0).
    """
    spec = cfg.cloth_spec()
    viewer = WebViewer(spec, host=host, port=port, obstacles=_obstacles(cfg, spec), camera=camera)
    try:
        scene = build_scene(cfg, gui=False)
    except BaseException:
        viewer.close()
        raise
    grippers = [*scene.user, *scene.robot]
    try:
        viewer.add_grippers(scene.user, scene.robot)
        user = BrowserUser(viewer, scene, cfg)
        viewer.publish(0.0, "interactive", scene.cloth.positions(), grippers)
        viewer.start()
        if on_ready is not None:
            on_ready(viewer, scene, user)
        print(f"dr-qp fold: you are the user at {viewer.url} (Ctrl-C ends the run)", flush=True)
        wall0 = time.perf_counter()
        while stop is None or not stop.is_set():
            user.apply()
            x = control_tick(scene, cfg, user.move)
            viewer.publish(scene.t, "interactive", x, grippers)
            time.sleep(max(0.0, scene.t - (time.perf_counter() - wall0)))  # real time
    finally:
        scene.session.close()
        viewer.close()
        write_interactive_metrics(
            scene, cfg, out, web=True, viewer_updates=viewer.updates, viewer_rate_hz=viewer.rate()
        )
    return 0
