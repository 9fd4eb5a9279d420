"""Worker processes for the work that parallelises over rollouts, episodes or conditions (sampling,
rendering, evaluation), and what every process pays before its first useful work.

Fresh interpreters, not forks: MuJoCo's OSMesa context and torch's threads do not survive a fork. A worker
imports only what its jobs need: torch is loaded by the first job that uses it, already limited to
one thread by the environment (``OMP_NUM_THREADS=1``), so a worker that only steps a simulator
never pays torch's import.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import pickle
import queue
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from gcl.errors import UserError, fault_point

PARENT_POLL_SECONDS = 0.5
CLOSE_SECONDS = 5.0


def _exit_with_parent(parent: int) -> None:
    """End this worker once its parent is gone (killed with no chance to shut the pool down): a
    spawned worker is reparented then, and would otherwise run on alone."""
    while True:
        time.sleep(PARENT_POLL_SECONDS)
        if os.getppid() != parent:
            os._exit(1)


def worker_init(parent: int | None = None) -> None:
    """Process defaults of a worker: OSMesa rendering, ``import gcl`` (one BLAS thread), one torch
    thread, and an exit when the parent process ``parent`` dies.

    Torch is not imported here (about 3 s of CPU): ``OMP_NUM_THREADS=1`` makes its intra-op pool
    one thread whenever a job imports it, which keeps results independent of the core count."""
    if parent is not None:
        threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True, name="parent-watch").start()
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    import gcl  # noqa: F401  (process defaults)

    if "torch" in sys.modules:  # loaded already (e.g. by the spawned parent's main module)
        sys.modules["torch"].set_num_threads(1)


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes, each started with :func:`worker_init`."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=worker_init, initargs=(os.getpid(),))


class WorkerDied(RuntimeError):
    """A worker process ended while it held a job (killed, out of memory, a crash in C code)."""


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker, chained as the cause of its copy here."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a copy that does (a UserError stays one)."""
    try:
        copy = pickle.loads(pickle.dumps(exc))
        if type(copy) is type(exc):
            return exc
    except Exception:  # noqa: BLE001 - any failure to round-trip means: send a plain copy
        pass
    if isinstance(exc, UserError):
        return UserError(str(exc))
    return RuntimeError(f"{type(exc).__name__}: {exc}")


def _dumps(message: Any) -> bytes:
    """Plain pickling (tensors by value): multiprocessing's pickler would pass torch storages as
    file descriptors, which only its own children may receive."""
    return pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)


def _read(conn: Any, inbox: "queue.SimpleQueue[bytes | None]") -> None:
    """Move every message from the parent into ``inbox`` as it arrives, None once the parent is gone."""
    while True:
        try:
            inbox.put(conn.recv_bytes())
        except (EOFError, OSError):
            inbox.put(None)
            return


def _serve(conn: Any, parent: int) -> None:
    """A worker's loop: ``(fn, args)`` in, ``("ok", fn(*args))`` or ``("error", exc, traceback)`` out,
    until the parent sends None or goes away. A reader thread takes the messages off the socket while
    a job runs, so the parent's send of a large one (a setup with an encoder's weights) never waits
    for the job to end."""
    worker_init(parent)
    inbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
    threading.Thread(target=_read, args=(conn, inbox), daemon=True, name="inbox").start()
    while True:
        data = inbox.get()
        if data is None:
            return
        try:
            message = pickle.loads(data)
            if message is None:
                return
            fn, args = message
            fault_point("worker:job")
            reply: tuple = ("ok", fn(*args))
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the parent
            reply = ("error", _portable(exc), traceback.format_exc())
        try:
            conn.send_bytes(_dumps(reply))
        except (EOFError, OSError):
            return


def serve(fd: int, parent: int) -> None:
    """Entry point of a :class:`WorkerProcess`: serve the parent on the socket ``fd``."""
    _serve(multiprocessing.connection.Connection(fd), parent)


class WorkerProcess:
    """One worker process that runs ``fn(*args)`` calls sent to it, one at a time, in order, and
    keeps its module state (simulators, encoders) between them. It exits with its parent.

    It is a fresh interpreter that imports only ``gcl.processes`` and what its calls need: unlike
    multiprocessing's spawn it does not run the parent's main module again (a script's imports, or
    its unguarded top level). It runs in a session of its own, so Ctrl-C reaches only the parent,
    which ends its workers."""

    def __init__(self) -> None:
        mine, theirs = socket.socketpair()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)  # the parent's imports resolve alike
        code = f"import gcl.processes as p; p.serve({theirs.fileno()}, {os.getpid()})"
        try:
            self.process = subprocess.Popen([sys.executable, "-c", code], pass_fds=(theirs.fileno(),), env=env,
                                            stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            theirs.close()
        self.connection = multiprocessing.connection.Connection(mine.detach())

    @property
    def pid(self) -> int:
        return self.process.pid

    def send(self, fn: Callable[..., Any], *args: Any) -> None:
        """Queue the call ``fn(*args)`` (``fn`` importable by name, ``args`` picklable)."""
        data = _dumps((fn, args))
        try:
            self.connection.send_bytes(data)
        except (BrokenPipeError, EOFError, OSError):
            raise self._died() from None

    def receive(self) -> Any:
        """The result of the oldest call sent; its exception, raised here, if it failed."""
        try:
            reply = pickle.loads(self.connection.recv_bytes())
        except (EOFError, OSError):
            raise self._died() from None
        if reply[0] == "ok":
            return reply[1]
        _, exc, text = reply
        raise exc from RemoteTraceback(text)

    def _died(self) -> WorkerDied:
        try:
            code = self.process.wait(1.0)
        except subprocess.TimeoutExpired:
            code = None
        return WorkerDied(f"worker process {self.pid} ended while it held a job (exit status {code})")

    def close(self, wait: bool = True) -> None:
        """Ask the worker to finish, then end it if it does not within :data:`CLOSE_SECONDS`
        (at once with ``wait=False``: a worker still on a job that nobody will collect)."""
        try:
            self.connection.send_bytes(_dumps(None))
        except (BrokenPipeError, EOFError, OSError):
            pass
        try:
            self.process.wait(CLOSE_SECONDS if wait else 0.01)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.connection.close()


def wait_any(workers: Iterable[WorkerProcess], timeout: float | None = None) -> list[WorkerProcess]:
    """The workers among ``workers`` with a result (or an end) ready to receive."""
    by_connection = {w.connection: w for w in workers}
    return [by_connection[c] for c in multiprocessing.connection.wait(list(by_connection), timeout)]

