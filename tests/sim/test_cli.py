"""The command line never loses a result: bad arguments, failed and interrupted runs.

The Ctrl-C tests send a real SIGINT to the process group of a real ``dr-qp fold`` and a real
``dr-qp sweep`` (7 nodes per side, a few seconds each), as a terminal does.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from dr_qp_cli import main

BAD = {
    "negative nodes": (["fold", "--nodes", "-3"], "nodes"),
    "not a number": (["fold", "--nodes", "x"], "--nodes"),
    "solver in pinv mode": (["fold", "--solver", "osqp"], "--solver"),
    "unknown solver": (["fold", "--mode", "qp", "--solver", "nosuch"], "nosuch"),
    "negative noise": (["fold", "--noise", "-1"], "noise"),
    "unknown choice": (["fold", "--mode", "fast"], "--mode"),
    "sweep nodes": (["sweep", "--nodes", "8", "--dry-run"], "nodes"),
    "sweep workers": (["sweep", "--workers", "0", "--dry-run"], "workers"),
    "probe nodes": (["probe", "--nodes", "-3"], "nodes"),
    "bench sizes": (["bench", "--sizes", "x"], "--sizes"),
    "outliers above 1": (["fold", "--outliers", "1.5"], "--outliers"),
    "dropout below 0": (["fold", "--dropout", "-0.1"], "--dropout"),
    "stale not a number": (["fold", "--stale", "often"], "--stale"),
    "negative latency": (["fold", "--latency", "-1"], "--latency"),
    "unknown occlusion": (["fold", "--occlusion", "lidar"], "--occlusion"),
    "sweep outliers above 1": (["sweep", "--outliers", "0,2", "--dry-run"], "outliers"),
    "sweep negative latency": (["sweep", "--latency", "-3", "--dry-run"], "latency"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_a_bad_argument_is_one_line_and_exit_status_2(case, tmp_path, capsys):
    argv, named = BAD[case]
    argv = [*argv, "--out", str(tmp_path / "out")]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert named in err and "error" in err
    assert not (tmp_path / "out").exists()  # nothing ran


@pytest.mark.parametrize("command", ["fold", "sweep"])
def test_an_unwritable_out_is_found_before_the_run(command, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    code = main([command, "--out", str(blocker / "out"), "--nodes", "7"])
    err = capsys.readouterr().err
    assert code == 2 and "out" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_a_run_that_fails_at_its_start_leaves_the_previous_run_as_it_was(tmp_path, capsys):
    out = tmp_path / "fold"
    out.mkdir()
    (out / "metrics.json").write_text('{"a": "good run"}')
    (out / "fold.png").write_bytes(b"picture")
    assert main(["fold", "--mode", "qp", "--solver", "nosuch", "--out", str(out)]) == 2
    assert (out / "metrics.json").read_text() == '{"a": "good run"}' and (out / "fold.png").read_bytes() == b"picture"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fold"]


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "dr_qp_cli", *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


def _ctrl_c(proc: subprocess.Popen) -> None:
    os.killpg(os.getpgid(proc.pid), signal.SIGINT)


def _wait_for(predicate, timeout: float = 120.0) -> None:
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout:
            raise AssertionError("timed out")
        time.sleep(0.05)


def _running_fold(out: Path) -> tuple[subprocess.Popen, bytearray, threading.Thread]:
    """A real 9 x 9 ``dr-qp fold`` into ``out``, once its progress bar is up, with its stderr read into ``seen``."""
    proc = _start(["fold", "--nodes", "9", "--no-gif", "--out", str(out)], Path.cwd())
    seen = bytearray()

    def pump() -> None:
        while byte := proc.stderr.read(1):
            seen.extend(byte)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    _wait_for(lambda: b"%" in seen)  # the progress bar is up: the fold is running
    return proc, seen, reader


def test_ctrl_c_during_a_fold_keeps_the_previous_outputs(tmp_path):
    out = tmp_path / "fold"
    out.mkdir()
    (out / "metrics.json").write_text('{"a": "good run"}')
    proc, seen, reader = _running_fold(out)
    _ctrl_c(proc)
    code = proc.wait(timeout=60)
    reader.join(timeout=10)
    err = seen.decode(errors="replace")
    assert code == 130, err
    assert "Traceback" not in err and "interrupted" in err.splitlines()[-1]
    assert (out / "metrics.json").read_text() == '{"a": "good run"}'
    recorded = json.loads((tmp_path / "fold.incomplete-metrics.json").read_text())
    assert "KeyboardInterrupt" in recorded["error"] and recorded["success"] is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fold", "fold.incomplete-metrics.json"]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


SWEEP = ["sweep", "--modes", "pinv", "--noise", "0.005", "--nodes", "7", "--seeds", "6", "--phase-time", "1.0"]


def test_ctrl_c_during_a_sweep_then_resume_loses_and_repeats_nothing(tmp_path):
    out = tmp_path / "sweep"
    argv = [*SWEEP, "--workers", "2", "--quiet", "--out", str(out)]
    proc = _start(argv, Path.cwd())
    results = out / "results.csv"
    _wait_for(lambda: results.exists() and len(_rows(results)) >= 2)
    _ctrl_c(proc)
    _, err = proc.communicate(timeout=60)
    err_text = err.decode(errors="replace")
    assert proc.returncode == 130, err_text
    assert "Traceback" not in err_text and "resume" in err_text
    first = _rows(results)
    ids = [r["run_id"] for r in first]
    assert 2 <= len(ids) < 6 and len(set(ids)) == len(ids)
    assert all((out / "runs" / r / "metrics.json").exists() for r in ids)

    again = _start(argv, Path.cwd())
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err.decode(errors="replace")
    rows = _rows(results)
    assert rows[: len(first)] == first  # what finished before the Ctrl-C is kept as it was
    assert len(rows) == 6 and len({r["run_id"] for r in rows}) == 6  # nothing lost, nothing twice
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(r["run_id"] for r in rows)


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process tree from /proc (Linux)")
def test_sigterm_stops_a_sweep_and_its_workers_as_ctrl_c_does(tmp_path):
    out = tmp_path / "sweep"
    proc = _start([*SWEEP, "--workers", "2", "--quiet", "--out", str(out)], Path.cwd())
    results = out / "results.csv"
    _wait_for(lambda: results.exists() and len(_rows(results)) >= 1)
    workers = _children(proc.pid)
    assert workers, "the sweep runs its folds in worker processes"
    proc.send_signal(signal.SIGTERM)  # to the parent only, as `kill PID` or a scheduler does
    _, err = proc.communicate(timeout=60)
    err_text = err.decode(errors="replace")
    assert proc.returncode == 130, err_text
    assert "Traceback" not in err_text and "resume" in err_text
    _wait_for(lambda: not any(Path(f"/proc/{w}").exists() for w in workers), timeout=30)
    assert 1 <= len(_rows(results)) < 6


# ------------------------------------------------------------------ rough edges a new user met


@pytest.mark.parametrize("argv", [["--help"], ["fold", "--help"], ["run", "fold"], ["sweep", "--dry-run"], []])
def test_without_pybullet_every_command_is_one_line_naming_the_sim_extra_and_exit_2(argv):
    code = (
        "import sys\n"
        "sys.modules['pybullet'] = None  # import pybullet raises ImportError, as where it is not installed\n"
        "from dr_qp_cli import main\n"
        f"sys.exit(main({argv!r}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, out.stderr
    assert len(lines) == 1 and "Traceback" not in out.stderr and not out.stdout, out.stderr
    assert '".[sim]"' in lines[0] and "pybullet" in lines[0]


@pytest.mark.parametrize("command", ["fold", "run", "sweep", "probe", "bench"])
def test_a_subcommands_usage_error_points_to_its_own_help(command, capsys):
    argv = [command, "fold", "--frobnicate"] if command == "run" else [command, "--frobnicate"]
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and len(err.splitlines()) == 1, err
    assert "--frobnicate" in err and f"(see dr-qp {command} --help)" in err


def test_run_names_the_scenario_and_fold_is_its_name_for_the_fold(tmp_path, capsys):
    assert main(["run", "overstretch", "--nodes", "5", "--no-gif", "--quiet", "--out", str(tmp_path / "o")]) == 0
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["scenario"] == "overstretch"
    code = main(
        ["fold", "--scenario", "overstretch", "--nodes", "5", "--no-gif", "--quiet", "--out", str(tmp_path / "f")]
    )
    assert code == 0
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("o", "f"))
    assert a["symmetry_error"] == b["symmetry_error"] and a["phases"] == b["phases"]


def test_run_a_coverage_task_reports_its_own_error_and_figures(tmp_path, capsys):
    out = tmp_path / "table"
    code = main(["run", "cloth-table", "--nodes", "5", "--no-gif", "--quiet", "--out", str(out)])
    printed = capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert code == (0 if m["success"] else 3)
    assert '"final_task_error_per_point"' in printed and "phase_symmetry" not in printed
    assert "task.png, task_error.png" in printed and (out / "task.png").exists() and not (out / "fold.png").exists()
    assert m["phase_symmetry"] == {} and m["symmetry_error"] == [] and len(m["task_error"]) == 200


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sigint_and_sigterm_during_a_fold_both_exit_130_and_keep_the_outputs(signum, tmp_path):
    out = tmp_path / "fold"
    proc, seen, reader = _running_fold(out)
    proc.send_signal(signum)  # to the process, as `kill` sends it
    code = proc.wait(timeout=60)
    reader.join(timeout=10)
    err = seen.decode(errors="replace")
    assert code == 130, err
    assert "Traceback" not in err and "interrupted" in err.splitlines()[-1]
    assert json.loads((tmp_path / "fold.incomplete-metrics.json").read_text())["success"] is False
