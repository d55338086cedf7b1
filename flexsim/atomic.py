"""Atomic file writes: a temporary file beside the target, then a rename.

A crash or an exception never leaves a half-written file at the target path.
"""

import contextlib
import os
import signal
import stat
import tempfile
from pathlib import Path

from flexsim.errors import SpecError

#: Temporary files being written, removed if the process is terminated (SIGTERM) mid-write.
_PENDING = set()
_previous_sigterm = None


def _on_sigterm(signum, frame):
    for tmp in list(_PENDING):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    handler = _previous_sigterm
    if callable(handler):
        handler(signum, frame)
    raise SystemExit(128 + signum)


def _install_sigterm():
    global _previous_sigterm
    with contextlib.suppress(ValueError):          # only the main thread may install handlers
        current = signal.getsignal(signal.SIGTERM)
        if current is not _on_sigterm:
            _previous_sigterm = current if callable(current) else None
            signal.signal(signal.SIGTERM, _on_sigterm)


def check_destination(path):
    """Refuse, before any work, a destination flexsim must not or cannot write.

    Only regular files are replaced (never a symlink, directory, device or pipe), and the folder
    must be writable.

    Raises
    ------
    SpecError
        Naming the path, what is there and what to do.
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise SpecError(f"output {str(path)!r}: cannot be checked ({exc.strerror}); choose another path") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        kind = ("a symbolic link" if stat.S_ISLNK(st.st_mode) else "a directory" if stat.S_ISDIR(st.st_mode)
                else "a device, pipe or socket")
        raise SpecError(f"output {str(path)!r} is {kind}: flexsim replaces only regular files; give a file path")
    parent = path.parent
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise SpecError(f"output {str(path)!r}: {str(probe)!r} is a file, not a folder; choose another path")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise SpecError(f"output {str(path)!r}: the folder {str(probe)!r} is not writable; choose another path")
    if probe == parent:
        # Permissions do not tell everything (read-only mounts, /proc): try a file there.
        try:
            with tempfile.TemporaryFile(dir=parent):
                pass
        except OSError as exc:
            raise SpecError(f"output {str(path)!r} cannot be written: {exc.strerror}; choose another path") from None
    return path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success.

    Use for writers that want a file name (savefig, np.savez, rerun's save). The target must be
    a regular file or absent (:func:`check_destination`); the temporary file is removed on any
    error and on SIGTERM.
    """
    path = check_destination(path)
    _install_sigterm()
    tmp = None
    try:
        # Ctrl-C or SIGTERM between creating the temporary and naming it here would leave it
        # behind (handlers run between any two bytecodes): both wait until it is registered.
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
            _PENDING.add(tmp)
            os.close(fd)
        except OSError as exc:
            raise SpecError(f"output {str(path)!r} cannot be written: {exc.strerror}; choose another path") from None
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        umask = os.umask(0)
        os.umask(umask)
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~umask)   # mkstemp makes 0600; give the file ordinary permissions
        check_destination(path)         # nothing became a link or a directory meanwhile
        os.replace(tmp, path)
    except OSError as exc:              # a full disk, a quota, a vanished folder: one line, nothing left
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise SpecError(f"output {str(path)!r} could not be written: {exc.strerror or exc}; free some space or "
                        f"choose another path (nothing was left half written)") from None
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
    finally:
        _PENDING.discard(tmp)


def write_text_atomic(path, text):
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)
