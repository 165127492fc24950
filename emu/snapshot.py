"""Snapshots by fork: keep a booted machine in one process, run each job in a forked child.

A run of the robot spends most of its cost booting. :func:`run_forked` runs one job in a child
forked from the current process, so the child starts from this process's state (copy on write)
and the parent's state stays as it was; the job's value comes back over a pipe. A child that
crashes, raises or hangs is reported (:class:`ChildFailed`), never waited on for ever: the
parent reads with a timeout, kills a child that overruns and always reaps it with waitpid.

:class:`ForkPool` starts worker processes (forked from here); each builds its own state once
(``init``) and then serves jobs, so ``-j N`` uses N cores with one boot each.

:func:`fork_available` says whether this platform forks (``BUGBOT_NO_FORK=1`` forces the
fallback, for tests and for platforms where forking a threaded process is unsafe).
"""

from __future__ import annotations

import gc
import os
import pickle
import select
import signal
import struct
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

__all__ = ["ChildFailed", "ForkPool", "fork_available", "run_forked"]

_HEADER = struct.Struct("<Q")
#: default wall-clock limit of one forked job (a safety net against a hung child, not a result)
DEFAULT_TIMEOUT_S = 600.0


def fork_available() -> bool:
    """Whether jobs can run in forked children here (``BUGBOT_NO_FORK=1`` says no)."""
    return hasattr(os, "fork") and os.environ.get("BUGBOT_NO_FORK", "") in ("", "0")


@dataclass(frozen=True)
class ChildFailed:
    """A forked job that returned no value: what happened (exit status, signal, exception)."""

    reason: str

    def __str__(self) -> str:
        return self.reason


# ---------------------------------------------------------------------- framing


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def send_msg(fd: int, obj: Any) -> None:
    """Write ``obj`` to ``fd`` as a length-prefixed pickle."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    _write_all(fd, _HEADER.pack(len(data)) + data)


class _Reader:
    """Incremental reader of length-prefixed pickles from one fd."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.buf = bytearray()
        self.eof = False

    def feed(self) -> bool:
        """Read what is available (the fd is readable); False at end of file."""
        chunk = os.read(self.fd, 1 << 20)
        if not chunk:
            self.eof = True
            return False
        self.buf += chunk
        return True

    def messages(self) -> Iterator[Any]:
        while len(self.buf) >= _HEADER.size:
            (n,) = _HEADER.unpack_from(self.buf)
            if len(self.buf) < _HEADER.size + n:
                return
            data = bytes(self.buf[_HEADER.size:_HEADER.size + n])
            del self.buf[:_HEADER.size + n]
            yield pickle.loads(data)


def recv_msg(fd: int, timeout_s: float | None = None) -> tuple[bool, Any]:
    """One message from ``fd``: ``(True, obj)``, or ``(False, "eof" | "timeout")``."""
    r = _Reader(fd)
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while True:
        for m in r.messages():
            return True, m
        left = None if deadline is None else max(0.0, deadline - time.monotonic())
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            return False, "timeout"
        if not r.feed():
            return False, "eof"


def _status_text(status: int) -> str:
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        return f"killed by signal {name}"
    return f"exit status {os.WEXITSTATUS(status)}"


# ---------------------------------------------------------------------- one child


def _child(job: Callable[[], Any], wr: int) -> None:
    """The body of a forked child: run ``job``, send ``("ok", value)`` or ``("error", text)``."""
    code = 0
    try:
        try:
            out: tuple[str, Any] = ("ok", job())
        except BaseException as e:  # noqa: BLE001 - everything is reported to the parent
            out = ("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
        try:
            send_msg(wr, out)
        except Exception as e:  # noqa: BLE001 - e.g. an unpicklable value
            send_msg(wr, ("error", f"cannot send the result: {type(e).__name__}: {e}"))
    except BaseException:  # noqa: BLE001
        code = 70
    finally:
        os._exit(code)


def run_forked(job: Callable[[], Any], *, timeout_s: float | None = DEFAULT_TIMEOUT_S) -> Any:
    """Run ``job()`` in a forked child; its value, or a :class:`ChildFailed` saying why not."""
    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()  # the child must not write the parent's buffered output again
        except (AttributeError, ValueError, OSError):
            pass
    rd, wr = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - runs in the child (coverage does not follow os._exit)
        os.close(rd)
        _child(job, wr)
    os.close(wr)
    try:
        ok, msg = recv_msg(rd, timeout_s)
    finally:
        os.close(rd)
    if not ok and msg == "timeout":
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    _, status = os.waitpid(pid, 0)
    if ok:
        tag, value = msg
        return value if tag == "ok" else ChildFailed(f"the child raised {value}")
    if msg == "timeout":
        return ChildFailed(f"the child ran longer than {timeout_s:g} s and was killed")
    return ChildFailed(f"the child ended without a result ({_status_text(status)})")


def freeze_heap() -> None:
    """Move every object to the GC's permanent generation before forking children.

    The collector then no longer touches the parent's objects in each child, so their pages
    stay shared (copy on write) instead of being copied by the first collection."""
    gc.collect()
    gc.freeze()


# ---------------------------------------------------------------------- a pool of workers


class WorkerDied(RuntimeError):
    """A worker process of a :class:`ForkPool` ended while it had a job."""


class ForkPool:
    """``jobs`` worker processes forked from here, each with its own state from ``init()``.

    ``serve(state, job)`` runs in the worker for each job sent to it; :meth:`map_until` hands
    out jobs and yields ``(job_id, value)`` as results arrive. Workers end when the pool closes.
    """

    def __init__(self, jobs: int, init: Callable[[], Any],
                 serve: Callable[[Any, Any], Any]) -> None:
        if jobs < 1:
            raise ValueError(f"a pool needs at least one worker, not {jobs}")
        self.workers: list[tuple[int, int, int]] = []  # (pid, command fd, result fd)
        for s in (sys.stdout, sys.stderr):
            try:
                s.flush()
            except (AttributeError, ValueError, OSError):
                pass
        for _ in range(jobs):
            c_rd, c_wr = os.pipe()
            r_rd, r_wr = os.pipe()
            pid = os.fork()
            if pid == 0:  # pragma: no cover - the worker process
                os.close(c_wr)
                os.close(r_rd)
                for _pid, cfd, rfd in self.workers:  # the earlier workers' parent ends
                    os.close(cfd)
                    os.close(rfd)
                self._worker(init, serve, c_rd, r_wr)
            os.close(c_rd)
            os.close(r_wr)
            self.workers.append((pid, c_wr, r_rd))
        self._closed = False

    @staticmethod
    def _worker(init: Callable[[], Any], serve: Callable[[Any, Any], Any], cmd: int,
                res: int) -> None:  # pragma: no cover - runs in the worker process
        code = 0
        try:
            try:
                state: Any = ("ok", init())
            except BaseException as e:  # noqa: BLE001
                state = ("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
            while True:
                ok, msg = recv_msg(cmd)
                if not ok or msg is None:
                    break
                job_id, job = msg
                if state[0] != "ok":
                    send_msg(res, (job_id, ChildFailed(f"the worker could not start: "
                                                       f"{state[1]}")))
                    continue
                try:
                    value = serve(state[1], job)
                except BaseException as e:  # noqa: BLE001
                    value = ChildFailed(f"the worker raised {type(e).__name__}: {e}\n"
                                        f"{traceback.format_exc()}")
                send_msg(res, (job_id, value))
        except BaseException:  # noqa: BLE001
            code = 70
        finally:
            os._exit(code)

    def map_until(self, jobs: Iterable[tuple[int, Any]],
                  stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[int, Any]]:
        """Send ``(job_id, job)`` pairs to idle workers; yield ``(job_id, value)`` as they end.

        No new job is sent once ``stop()`` is true; the jobs already running still report."""
        it = iter(jobs)
        busy: dict[int, int] = {}  # worker index -> job id
        readers = {i: _Reader(w[2]) for i, w in enumerate(self.workers)}
        exhausted = False
        while True:
            for i, w in enumerate(self.workers):
                if i in busy or exhausted or stop():
                    continue
                nxt = next(it, None)
                if nxt is None:
                    exhausted = True
                    break
                send_msg(w[1], nxt)
                busy[i] = nxt[0]
            if not busy:
                return
            fds = {self.workers[i][2]: i for i in busy}
            ready, _, _ = select.select(list(fds), [], [])
            for fd in ready:
                i = fds[fd]
                r = readers[i]
                if not r.feed():
                    raise WorkerDied(f"worker {i} (pid {self.workers[i][0]}) ended while "
                                     f"running job {busy[i]}")
                for job_id, value in r.messages():
                    busy.pop(i, None)
                    yield job_id, value

    def close(self) -> None:
        """Tell every worker to end and reap it (killing one that does not end in 10 s)."""
        if self._closed:
            return
        self._closed = True
        for _pid, cfd, _rfd in self.workers:
            try:
                send_msg(cfd, None)
            except OSError:
                pass
            os.close(cfd)
        for pid, _cfd, rfd in self.workers:
            deadline = time.monotonic() + 10.0
            while True:
                done, _ = os.waitpid(pid, os.WNOHANG)
                if done:
                    break
                if time.monotonic() > deadline:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                    break
                time.sleep(0.01)
            os.close(rfd)

    def __enter__(self) -> ForkPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
