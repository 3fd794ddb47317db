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
        assert rec._process.exitcode == 0
        print("ok")
        """
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["ok"]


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
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["ok"]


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
