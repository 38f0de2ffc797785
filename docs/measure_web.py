"""Measure the browser view of the fold: its update rate, the fold's slowdown, and a screenshot.

Runs the scripted fold three times at each size, one run at a time: without the viewer, with it
and no browser, and with a headless Debian Chromium on the page all along (on this machine,
counting the websocket messages it receives).  Writes ``docs/generated/web_view.png`` (the page
during the first fold, with the obstacle) and prints the numbers of docs/web.md.  Needs the web
and test extras and /usr/bin/chromium::

    python docs/measure_web.py [--nodes 15 25]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import time
from pathlib import Path
from typing import Any

from dr_qp_sim.cloth import ClothSpec
from dr_qp_sim.experiment import FoldConfig, default_obstacle, run_fold
from dr_qp_sim.web import HEADLESS_CHROMIUM, HEADLESS_CHROMIUM_ARGS, WebViewer

SHOT = Path(__file__).parent / "generated" / "web_view.png"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def watch(url: str, done: Any, sim_time: Any, shot_at: float, stamps: Any) -> None:
    """A browser on the page until ``done`` (a separate process): times of the websocket messages, a screenshot."""
    from playwright.sync_api import sync_playwright

    received: list[float] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=HEADLESS_CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
        page = browser.new_page(viewport={"width": 1000, "height": 700})
        page.on("websocket", lambda ws: ws.on("framereceived", lambda _: received.append(time.perf_counter())))
        page.goto(url)
        try:  # the notice that WebGL runs in software (no GPU here) would cover the picture
            page.locator(".mantine-Notification-closeButton").first.click(timeout=5000)
        except Exception:
            pass
        shot = False
        while not done.is_set():
            page.wait_for_timeout(100)
            if shot_at > 0 and not shot and sim_time.value >= shot_at:
                page.screenshot(path=str(SHOT))
                shot = True
        browser.close()
    stamps.put(received)


def measure(nodes: int, shot_at: float | None) -> dict:
    cfg = FoldConfig(nodes=nodes, gif=False, obstacle=shot_at is not None)
    c0 = time.process_time()
    plain = run_fold(cfg, None, progress=False).metrics["wall_time_s"]
    c1 = time.process_time()
    unwatched = WebViewer(ClothSpec(side=cfg.side, n=nodes), port=free_port())
    alone = run_fold(cfg, None, progress=False, observer=unwatched.observer()).metrics["wall_time_s"]
    c2 = time.process_time()
    unwatched.close()
    spec = ClothSpec(side=cfg.side, n=nodes)
    obstacles = (default_obstacle(spec.side, spec.top),) if cfg.obstacle else ()
    viewer = WebViewer(spec, port=free_port(), obstacles=obstacles)
    ctx = mp.get_context("spawn")
    done, sim_time, queue = ctx.Event(), ctx.Value("d", 0.0), ctx.Queue()
    browser = ctx.Process(target=watch, args=(viewer.url, done, sim_time, shot_at or 0.0, queue))
    browser.start()
    while not viewer.server.get_clients():  # the page is open before the fold starts
        time.sleep(0.05)
    time.sleep(1.0)
    observe = viewer.observer()

    def observer(t: float, *args: Any) -> None:
        observe(t, *args)
        sim_time.value = t

    c3 = time.process_time()
    result = run_fold(cfg, None, progress=False, observer=observer)
    c4 = time.process_time()
    done.set()
    received = queue.get(timeout=60)
    browser.join()
    viewer.close()
    stamps = received[10:]  # after the scene's first messages
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else float("nan")
    return {
        "nodes": nodes,
        "fold_wall_s": round(plain, 2),
        "fold_cpu_s": round(c1 - c0, 2),
        "unwatched_web_fold_cpu_s": round(c2 - c1, 2),
        "web_fold_cpu_s": round(c4 - c3, 2),
        "unwatched_web_fold_wall_s": round(alone, 2),
        "unwatched_rate_hz": round(unwatched.rate() or float("nan"), 1),
        "web_fold_wall_s": round(result.metrics["wall_time_s"], 2),
        "server_updates": viewer.updates,
        "server_rate_hz": round(viewer.rate() or float("nan"), 1),
        "browser_messages": len(stamps),
        "browser_rate_hz": round((len(stamps) - 1) / span, 1),
        "load_average": round(os.getloadavg()[0], 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, nargs="+", default=[15, 25])
    parser.add_argument("--shot-at", type=float, default=2.5, help="sim time of the screenshot, s (largest n)")
    args = parser.parse_args()
    for n in args.nodes:
        shot = args.shot_at if n == max(args.nodes) else None
        print(json.dumps(measure(n, shot)), flush=True)


if __name__ == "__main__":
    main()
