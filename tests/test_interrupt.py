"""Interrupted and failed runs leave the old output or nothing (issue 18): atomic files written
through symlinks with the umask's permissions, run directories built aside, and ``jaxresect
run`` interrupted at several stages (in-process, and by a real SIGINT)."""

import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from jaxresect import pipeline
from jaxresect.io.fs import OutputError, atomic_write_text, check_writable, staged_dir


def _tree(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else None
            for p in sorted(root.rglob("*"))}


def _old_run(parent: Path) -> Path:
    old = parent / "run"
    (old / "figures").mkdir(parents=True)
    for name in ("motion.csv", "summary.json", "report.html", "analysis.json"):
        (old / name).write_text(f"old {name}\n")
    (old / "figures" / "heave.png").write_bytes(b"old png")
    return old


# ------------------------------------------------------------------------------ files
def test_atomic_write_through_symlink_with_umask(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old\n")
    os.chmod(real, 0o640)
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    atomic_write_text(link, "new\n")
    assert link.is_symlink() and real.read_text() == "new\n"
    assert stat.S_IMODE(real.stat().st_mode) == 0o640          # the old file's mode is kept
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "fresh.csv", "x\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "fresh.csv").stat().st_mode) == 0o640  # 0666 & ~027
    atomic_write_text(tmp_path / "fresh2.csv", "x\n")
    assert stat.S_IMODE((tmp_path / "fresh2.csv").stat().st_mode) == 0o666 & ~old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh.csv", "fresh2.csv",
                                                          "link.csv", "real.csv"]


def test_non_regular_outputs_are_refused_or_written_through(tmp_path):
    """A directory or a device is refused; a FIFO and ``/dev/null`` are written into as a
    shell redirect would (the node stays what it is); a trailing ``/`` or an over-long name is
    one line naming the path."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for target, what in ((tmp_path, "a directory"), (Path("/dev/full"), "a device")):
        if not target.exists():
            continue
        with pytest.raises(OutputError, match=f"{target}: is {what}, not a regular file"):
            atomic_write_text(target, "x\n")
        with pytest.raises(ValueError, match="not a regular file"):
            check_writable(target)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    assert check_writable(fifo, force=False) == fifo
    atomic_write_text(fifo, "through the pipe\n")
    reader.join(10)
    assert got == ["through the pipe\n"] and stat.S_ISFIFO(fifo.stat().st_mode)
    atomic_write_text(os.devnull, "discarded\n")
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]       # nothing staged left
    with pytest.raises(OutputError, match="p.csv/: ends with '/'"):
        check_writable(f"{tmp_path}/p.csv/")
    for long in (tmp_path / ("x" * 300 + ".csv"), tmp_path / (("d" * 200 + "/") * 25) / "p.csv"):
        for call in (lambda: check_writable(long), lambda: atomic_write_text(long, "x")):
            with pytest.raises(OutputError, match=r"cannot be written \(File name too long\)"):
                call()
    with pytest.raises(OutputError, match="exists .use --force"):
        (tmp_path / "a.csv").write_text("a")
        check_writable(tmp_path / "a.csv", force=False)


# ------------------------------------------------------------------------ directories
@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_staged_dir_leaves_the_old_directory_on_failure(tmp_path, error):
    old = _old_run(tmp_path)
    before = _tree(old)
    with pytest.raises(type(error)):
        with staged_dir(old, force=True) as stage:
            (stage / "motion.csv").write_text("half\n")
            raise error
    assert _tree(old) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]    # no staging left
    with pytest.raises(type(error)):
        with staged_dir(tmp_path / "a" / "b" / "new", force=False) as stage:
            (stage / "x").write_text("x")
            raise error
    assert not (tmp_path / "a").exists()                            # nothing at all


def test_staged_dir_replaces_the_whole_old_run(tmp_path):
    old = _old_run(tmp_path)
    with staged_dir(old, force=True) as stage:
        (stage / "motion.csv").write_text("new\n")
    assert _tree(old) == {"motion.csv": b"new\n"}                   # no stale report/figures
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    with pytest.raises(ValueError, match="not empty .use --force"):
        with staged_dir(old, force=False):
            pass


# ------------------------------------------------------------------------ jaxresect run
@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from jaxresect.synthetic import RegularWaves, default_scene, simulate

    sim = simulate(default_scene(320, 180), RegularWaves(), seconds=0.3, fps=30, seed=3)
    return sim.write(tmp_path_factory.mktemp("clip"))


def _argv(clip, out):
    return ["run", str(clip["video"]), "--camera", str(clip["camera"]), "--targets",
            str(clip["targets"]), "--seeds", str(clip["seeds"]), "--out", str(out), "--force",
            "--no-progress"]


@pytest.mark.parametrize("stage", ["tracking", "resection"])
def test_run_interrupted_at_a_stage_leaves_the_old_run(clip, tmp_path, monkeypatch, capsys,
                                                       stage):
    """An interrupt (Ctrl-C) at the start of a stage: exit 130, one line, the old run as it
    was and no staging directory left (the earlier stages' files were written aside)."""
    import contextlib

    from jaxresect.cli import main

    real_bar = pipeline.progress_bar
    seen = []

    @contextlib.contextmanager
    def interrupting_bar(label, enabled=True, total=None):
        if label == stage:
            seen.append(sorted(p.name for d in tmp_path.glob(".run.new-*") for p in d.iterdir()))
            raise KeyboardInterrupt
        with real_bar(label, enabled, total) as update:
            yield update

    monkeypatch.setattr(pipeline, "progress_bar", interrupting_bar)
    old = _old_run(tmp_path)
    before = _tree(old)
    assert main(_argv(clip, old)) == 130
    err = capsys.readouterr().err.strip()
    assert err == "jaxresect: interrupted"
    assert _tree(old) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    if stage == "resection":   # tracking had written its files, into the staging directory
        assert seen == [["observations.csv", "overlay.png"]]


def test_a_swallowed_interrupt_still_stops_every_commit(tmp_path):
    """Python may raise the ``KeyboardInterrupt`` of a SIGINT inside a callback that swallows it
    (JAX's garbage-collector hook printed "Exception ignored" and the run went on to exit 0):
    the latch makes the next commit raise instead of writing the interrupted run."""
    from jaxresect.io import fs as _fs

    f = tmp_path / "out.txt"
    f.write_text("old")
    run = tmp_path / "run"
    run.mkdir()
    (run / "poses.csv").write_text("old")
    old = signal.getsignal(signal.SIGINT)
    try:
        _fs.catch_interrupts()
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except KeyboardInterrupt:
            pass                                    # swallowed, as in a gc callback
        assert _fs.interrupted()
        with pytest.raises(KeyboardInterrupt):
            atomic_write_text(f, "new")
        with pytest.raises(KeyboardInterrupt):
            with staged_dir(run, force=True) as stage:
                (stage / "poses.csv").write_text("new")
    finally:
        signal.signal(signal.SIGINT, old)
        _fs._interrupted.clear()
    assert f.read_text() == "old"
    assert (run / "poses.csv").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt", "run"]


def test_an_interrupt_swallowed_in_a_gc_callback_prints_no_traceback(tmp_path):
    """The CI failure of stop 13: SIGINT landed in JAX's gc callback, Python printed
    "Exception ignored ... Traceback" on stderr.  Reproduced with a gc callback of our own."""
    code = (
        "import gc, os, signal, sys, time\n"
        "from jaxresect.io import fs as _fs\n"
        "_fs.catch_interrupts()\n"
        "def cb(phase, info):\n"
        "    if phase == 'start':\n"
        "        os.kill(os.getpid(), signal.SIGINT); time.sleep(0.5)\n"
        "gc.callbacks.append(cb)\n"
        "gc.collect()\n"
        "gc.callbacks.remove(cb)\n"
        "print('latched' if _fs.interrupted() else 'lost')\n"
        "def bad(phase, info):\n"
        "    raise ValueError('x')\n"
        "gc.callbacks.append(bad); gc.collect(); gc.callbacks.remove(bad)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "latched"
    assert "KeyboardInterrupt" not in proc.stderr, proc.stderr
    assert "ValueError: x" in proc.stderr          # other unraisables are still reported


@pytest.mark.parametrize("sig, status, last", [
    ("SIGINT", 130, "jaxresect: interrupted"),
    pytest.param("SIGTERM", 143, "jaxresect: interrupted (SIGTERM)", marks=pytest.mark.slow),
    pytest.param("SIGHUP", 129, "jaxresect: interrupted (SIGHUP)", marks=pytest.mark.slow)])
def test_run_killed_by_a_signal_leaves_the_old_run(clip, tmp_path, sig, status, last):
    """A real SIGINT, SIGTERM or SIGHUP while ``jaxresect run`` solves (tracking done: its
    files are in the staging directory): the old run intact, no staging left, the shell's
    status (128 + the signal's number)."""
    old = _old_run(tmp_path)
    before = _tree(old)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    proc = subprocess.Popen([sys.executable, "-m", "jaxresect.cli", *_argv(clip, old)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".run.new-*/observations.csv")) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(getattr(signal, sig))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err[-2000:]
    assert err.strip().splitlines()[-1] == last and "Traceback" not in err
    assert _tree(old) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_killed_runs_staging_is_swept_by_the_next_run(tmp_path):
    """After a SIGKILL nothing could clean up: the next run of the same output sweeps the
    staging a dead process left (directories and temporary files, by the process id in their
    names), and leaves a live process's alone."""
    dead, live = _dead_pid(), os.getppid()
    old = _old_run(tmp_path)
    stale = [tmp_path / f".run.new-{dead}-abc", tmp_path / f".run.old-{dead}-def"]
    for d in stale:
        (d / "figures").mkdir(parents=True)
        (d / "figures" / "x.png").write_bytes(b"partial")
    busy = tmp_path / f".run.new-{live}-ghi"
    busy.mkdir()
    tmp_file = tmp_path / f".p.csv.tmp-{dead}-xyz.csv"
    tmp_file.write_text("partial")
    with staged_dir(old, force=True) as stage:
        (stage / "motion.csv").write_text("new\n")
    atomic_write_text(tmp_path / "p.csv", "new\n")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(["run", "p.csv", busy.name]), left
    assert (old / "motion.csv").read_text() == "new\n"


def test_truncated_video_is_reported(clip, tmp_path, capsys):
    """The container says 9 frames; a file cut in half decodes fewer: a warning says so."""
    from jaxresect.cli import main

    cut = tmp_path / "cut.avi"
    data = Path(clip["video"]).read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    rc = main(["track", str(cut), "--seeds", str(clip["seeds"]), "--out",
               str(tmp_path / "obs.csv"), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "warning: " in out and "truncated video" in out


# ------------------------------------------------------------------------------ report
def test_report_is_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    """``build_report`` writes aside: an interrupt leaves the previous report as it was, and a
    new report leaves no figure of the previous one behind."""
    import numpy as np

    from jaxresect import io, report
    from jaxresect.report import sections

    run = tmp_path / "run"
    run.mkdir()
    t = np.arange(90) / 30
    table = {"frame": np.arange(90), "time": t, "status": np.zeros(90, int),
             **{d: np.zeros(90) for d in ("surge", "sway", "roll", "pitch", "yaw")},
             "heave": 0.1 * np.sin(2 * np.pi * t)}
    io.write_table(run / "motion.csv", table)
    report.build_report(run, report.ReportOptions(period=1.0))
    before = _tree(run)
    assert "report.html" in before and any(k.startswith("figures/") for k in before)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(sections, "residuals_section", interrupted)
        with pytest.raises(KeyboardInterrupt):
            report.build_report(run)
    assert _tree(run) == before
    report.build_report(run)                      # no --period: no harmonic figures
    after = _tree(run)
    harmonic = {k for k in before if k.startswith("figures/") and k not in after}
    assert harmonic and not any(k.startswith("figures/") and k not in before for k in after)
    assert not [p for p in run.iterdir() if p.name.startswith(".")]
