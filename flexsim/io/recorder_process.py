"""A recording writer forked at the start of ``flexsim run``, so that importing the recording
library (rerun-sdk: about 0.35 s, more than a third of a short run's start-up) and the FEM stack
(scipy) happens on the second core while this process imports MuJoCo and simulates. The finished
:class:`RunResult` goes to it through a pipe; it adds the linear FEM twin if asked
(:func:`flexsim.sim.mujoco_loop.with_linear_twin`), writes the ``.rrd`` with
:func:`flexsim.io.record.record_run` (atomic, as always) and answers with the error or None and the
twin.

POSIX only (``os.fork``); :func:`start` returns None elsewhere, or if the fork fails, and the
caller writes the recording itself. Fork happens before numpy, MuJoCo or any thread exists.
"""

from __future__ import annotations

import os
import pickle

__all__ = ["RecorderProcess", "start"]


class RecorderProcess:
    """The parent's handle on a forked recording writer."""

    def __init__(self, pid, to_child, from_child):
        self.pid, self._to_child, self._from_child = pid, to_child, from_child

    def record(self, result, path, title, twin=None):
        """Have the child write ``path`` — after adding the linear twin of ``twin = (spec,
        controller)`` if given. Returns the result as recorded (with its twin), or None if the
        child is gone (the caller then does it all in-process, which reports any real error)."""
        try:
            with os.fdopen(self._to_child, "wb") as f:
                pickle.dump((result, str(path), title, twin), f, protocol=pickle.HIGHEST_PROTOCOL)
            with os.fdopen(self._from_child, "rb") as f:
                error, linear, linear_metrics = pickle.load(f)
        except (EOFError, BrokenPipeError, OSError, pickle.UnpicklingError, ValueError, TypeError):
            return None
        finally:
            self._reap()
        if error is not None:
            from flexsim.errors import FlexsimError

            raise FlexsimError(f"writing the recording {path}: {error}")
        import dataclasses

        return dataclasses.replace(result, linear=linear, linear_metrics=linear_metrics)

    def cancel(self):
        """No recording after all: the child sees the pipe close and exits without writing."""
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        self._reap()

    def _reap(self):
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass


def start():
    """Fork the writer; None where that is not possible."""
    if not hasattr(os, "fork"):
        return None
    to_child_r, to_child_w = os.pipe()
    from_child_r, from_child_w = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        for fd in (to_child_r, to_child_w, from_child_r, from_child_w):
            os.close(fd)
        return None
    if pid:
        os.close(to_child_r)
        os.close(from_child_w)
        return RecorderProcess(pid, to_child_w, from_child_r)
    # --- the child: import, wait for the result, write, answer, exit ----------------------------
    status = 1
    try:
        os.close(to_child_w)
        os.close(from_child_r)
        from flexsim.io import record                            # the import this process exists to overlap
        from flexsim.model import fem                               # noqa: F401 - unpickling the result, the twin
        from flexsim.sim import mujoco_loop                         # noqa: F401

        with os.fdopen(to_child_r, "rb") as f:
            try:
                result, path, title, twin = pickle.load(f)
            except EOFError:                            # cancelled, or the parent is gone
                os._exit(0)
        try:
            if twin is not None:
                result = mujoco_loop.with_linear_twin(result, *twin)
            record.record_run(result, path, title=title)
            reply = (None, result.linear, result.linear_metrics)
        except Exception as exc:                        # noqa: BLE001 - sent to the parent, which reports it
            reply = (f"{type(exc).__name__}: {exc}", None, None)
        with os.fdopen(from_child_w, "wb") as f:
            pickle.dump(reply, f)
        status = 0
    except BaseException:                               # noqa: BLE001 - interrupted: nothing was written
        pass
    finally:
        os._exit(status)
