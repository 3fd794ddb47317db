"""The recorder process: forked before a run, it imports rerun and makes the recording.

The fork is tested in fresh interpreters (``python -c``), single-threaded and without rerun
as a user's ``swarmsim run`` is: the test process has rerun imported once a recording test
has run, and :func:`can_fork_recorder` then rightly refuses to fork.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap

import pytest

from swarmsim.errors import ScenarioError
from swarmsim.recording.inputs import RecordingError


def _assert_ok(run: subprocess.CompletedProcess) -> None:
    """The script ran to its end: exit 0 and its one line ``ok``."""
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["ok"]


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )


def test_errors_pickle_with_their_fields():
    """What the recorder raises reaches the parent whole: source, key, value, allowed."""
    for cls in (RecordingError, ScenarioError):
        err = cls("run.toml", "factory.size", -3, "an integer >= 2")
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is cls
        assert (back.source, back.key, back.value, back.allowed) == (
            "run.toml",
            "factory.size",
            -3,
            "an integer >= 2",
        )
        assert str(back) == str(err)


def test_recorder_runs_calls_in_a_child_that_has_rerun():
    run = _python(
        """
        import os, sys
        from swarmsim.recording.background import start_recorder
        from swarmsim.recording.inputs import RecordingError

        def where():
            return os.getpid(), "rerun" in sys.modules

        def bad():
            raise RecordingError("trips", "kind", "teleport", "one of loaded, empty")

        rec = start_recorder()
        assert rec is not None
        with rec:
            pid, has_rerun = rec.call(where)
            assert pid == rec.pid != os.getpid() and has_rerun
            assert "rerun" not in sys.modules  # the parent never imports it
            try:
                rec.call(bad)
            except RecordingError as exc:
                assert (exc.source, exc.key, exc.value) == ("trips", "kind", "teleport")
            else:
                raise AssertionError("no error raised")
            assert rec.call(where)[0] == pid  # the child serves on after an error
            rec.submit(where)  # submit returns at once; result waits
            for wrong in (lambda: rec.submit(where), lambda: (rec.result(), rec.result())):
                try:
                    wrong()  # a second submit while busy; a result nobody submitted
                except RuntimeError as exc:
                    assert "busy" in str(exc) or "nothing was submitted" in str(exc), exc
                else:
                    raise AssertionError("no error raised")
        assert rec._process.exitcode == 0
        print("ok")
        """
    )
    _assert_ok(run)


def test_recorder_failures_are_reported():
    """A result that does not pickle, and a child that dies, raise in the parent."""
    run = _python(
        """
        import os
        from swarmsim.recording.background import start_recorder

        def unpicklable():
            return lambda: None

        def die():
            os._exit(7)

        with start_recorder() as rec:
            try:
                rec.call(unpicklable)
            except RuntimeError as exc:
                assert "recorder process failed" in str(exc) and "pickle" in str(exc), exc
            else:
                raise AssertionError("no error raised")
            try:
                rec.call(die)
            except RuntimeError as exc:
                assert "ended unexpectedly (exit code 7)" in str(exc), exc
            else:
                raise AssertionError("no error raised")
        print("ok")
        """
    )
    _assert_ok(run)


@pytest.mark.parametrize(
    "setup, why",
    [
        ("import threading; threading.Thread(target=ev.wait).start()", "a second thread"),
        ("import rerun", "rerun imported"),
        ("os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})", "one CPU"),
    ],
)
def test_no_fork_where_it_is_unsafe_or_useless(setup, why):
    if "affinity" in setup and not hasattr(__import__("os"), "sched_setaffinity"):
        pytest.skip("no CPU affinity on this platform")
    run = _python(
        f"""
        import os, threading
        from swarmsim.recording.background import can_fork_recorder, start_recorder
        ev = threading.Event()
        assert can_fork_recorder()
        {setup}
        print(can_fork_recorder(), start_recorder())
        ev.set()
        """
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["False", "None"], why


def test_an_exception_that_does_not_unpickle_is_reported_with_its_traceback():
    """An exception whose ``__init__`` needs other arguments pickles but cannot be rebuilt:
    the parent gets the child's traceback, not a TypeError from unpickling."""
    run = _python(
        """
        from swarmsim.recording.background import start_recorder

        class Odd(Exception):
            def __init__(self, a, b):
                super().__init__(f"{a} and {b}")

        def odd():
            raise Odd("left", "right")

        with start_recorder() as rec:
            try:
                rec.call(odd)
            except RuntimeError as exc:
                assert "recorder process failed" in str(exc), exc
                assert "Odd: left and right" in str(exc), exc
            else:
                raise AssertionError("no error raised")
        print("ok")
        """
    )
    _assert_ok(run)


def test_ctrl_c_stops_the_recorder_at_once_and_leaves_no_partial_file(tmp_path):
    """Ctrl-C while the child writes a file: the parent does not wait for it to finish
    (it would write the file after the user gave up), and the partial file is removed."""
    run = _python(
        f"""
        import signal, time
        from pathlib import Path
        from swarmsim.recording.background import CLOSE_TIMEOUT_S, start_recorder

        d = Path({str(tmp_path)!r})

        def slow_write(target):
            from swarmsim.io import atomic_path

            with atomic_path(target) as tmp:
                tmp.write_text("half a recording")
                time.sleep(60)

        fired = []

        def ctrl_c_once_writing(*_):
            if any(d.iterdir()):  # the child is inside atomic_path
                signal.setitimer(signal.ITIMER_REAL, 0)
                fired.append(time.perf_counter())
                raise KeyboardInterrupt

        signal.signal(signal.SIGALRM, ctrl_c_once_writing)
        rec = start_recorder()
        try:
            with rec:
                signal.setitimer(signal.ITIMER_REAL, 0.05, 0.05)
                rec.call(slow_write, d / "run.rrd")
        except KeyboardInterrupt:
            pass  # __exit__ has run: the child is reaped
        waited = time.perf_counter() - fired[0]
        print(rec._process.exitcode, sorted(p.name for p in d.iterdir()), waited < CLOSE_TIMEOUT_S / 5)
        """
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["143", "[]", "True"], run.stdout


def test_the_recorder_dies_with_its_parent(tmp_path):
    """A parent killed outright (SIGKILL: no cleanup) while the child is busy: the kernel
    stops the child (PR_SET_PDEATHSIG), instead of letting it finish and write for nobody."""
    import os
    import signal
    import time

    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux only")
    flag = tmp_path / "busy"
    parent = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(
                f"""
                import os, time
                from pathlib import Path
                from swarmsim.recording.background import start_recorder

                def busy():
                    Path({str(flag)!r}).write_text(str(os.getpid()))
                    time.sleep(60)

                with start_recorder() as rec:
                    rec.call(busy)
                """
            ),
        ]
    )
    try:
        deadline = time.monotonic() + 60
        while not (flag.exists() and flag.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        child = int(flag.read_text())
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)

        def gone() -> bool:
            try:
                with open(f"/proc/{child}/stat") as fh:
                    return fh.read().rsplit(")", 1)[1].split()[0] == "Z"  # reaped soon
            except FileNotFoundError:
                return True

        deadline = time.monotonic() + 5
        while not gone() and time.monotonic() < deadline:
            time.sleep(0.05)
        still = not gone()
        if still:
            os.kill(child, signal.SIGKILL)  # the process this test started
        assert not still, "the recorder outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def test_the_command_line_and_the_recording_errors_do_not_import_rerun():
    """``swarmsim run`` must not import rerun in the parent (the recorder does, meanwhile):
    the package's names load lazily, and only the recording module itself pulls rerun in."""
    run = _python(
        """
        import sys
        import swarmsim.cli.main, swarmsim.cli.run
        from swarmsim.recording import RecordingError
        swarmsim.cli.main.build_parser()
        print("rerun" in sys.modules)
        import swarmsim.recording
        swarmsim.recording.record_run
        print("rerun" in sys.modules)
        """
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["False", "True"]
