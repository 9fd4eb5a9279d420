"""Where rollouts run: in this process, in spawned worker processes, or in Ray actors, behind one
interface (:class:`Executor`), so the results never depend on which.

A job is ``fn(*args)`` or, with a :class:`Setup`, ``fn(context, *args)``: the context is what
the setup builds once per worker and keeps across jobs and iterations (the task's simulators and,
with vision, the worker's own copy of the encoder). Workers are started once per stage and live
until it ends, so their start-up (imports, building a simulator) is paid once, not per iteration.
Jobs go to whichever worker is free; a job's outcome depends only on its arguments (every rollout
has its own seed, a simulator is reset exactly for each rollout), so the order is immaterial.

The stage body opens an executor and makes it the *active* one (:func:`using`); the samplers of
:mod:`gcl.algorithms.rollouts` run on the active executor, this process when none is.

- :class:`InProcess`: this process (``workers = 1``), on the caller's own task and encoder;
- :class:`LocalPool`: ``workers`` worker processes (:class:`gcl.processes.WorkerProcess`);
- :class:`RayPool`: ``workers`` Ray actors (``ray_address``: ``local`` starts Ray in this process,
  ``auto`` or ``host:port`` joins a running cluster), ``workers − 1`` of them beside this process
  with ``share``; Ray starts in a background thread while this process runs the first jobs. Ray is
  imported only here, only when asked.
"""

from __future__ import annotations

import abc
import atexit
import contextlib
import os
import re
import shutil
import tempfile
import threading
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcl.console import log
from gcl.envs import TASKS, Task, get_task
from gcl.errors import UserError, fault_point
from gcl.processes import WorkerProcess, wait_any, worker_init

RAY_LOCAL = "local"
RETRIES = 2  # times a job is sent again after its worker ended while holding it
OnResult = Callable[[int, Any], None]
_FAILED = object()  # a job's result slot when the job raised


# -- what a worker holds -------------------------------------------------------------------------
@dataclass(frozen=True)
class TaskRecipe:
    """What rebuilds a task in another process (or on another machine): a built-in task's name, or
    a dataset task's spec with the text of its model files (robosuite rewrites their asset paths
    for the machine it runs on)."""

    name: str | None = None
    spec: dict[str, Any] | None = None
    models: dict[str, str] = field(default_factory=dict)
    task: Task | None = None  # any other task, sent as it is (it must pickle)

    @classmethod
    def of(cls, task: Task) -> "TaskRecipe":
        from gcl.envs.robosuite_dataset import RobosuiteDatasetTask

        if task.name in TASKS and get_task(task.name) is task:
            return cls(name=task.name)
        if isinstance(task, RobosuiteDatasetTask):
            models = {}
            for split in task.spec.conditions.values():
                for cond in split:
                    rel = cond.get("model_file")
                    if rel and rel not in models:
                        path = task.root / rel
                        if not path.is_file():
                            raise UserError(f"{path}: model file of task {task.name}: not found")
                        models[rel] = path.read_text()
            return cls(spec=task.spec.to_json(), models=models)
        return cls(task=task)

    def build(self) -> Task:
        if self.name is not None:
            return get_task(self.name)
        if self.spec is not None:
            from gcl.envs.robosuite_dataset import DatasetTaskSpec, RobosuiteDatasetTask

            root = Path(tempfile.mkdtemp(prefix="gcl-task-"))
            atexit.register(shutil.rmtree, root, True)
            for rel, text in self.models.items():
                path = root / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(text)
            return RobosuiteDatasetTask(DatasetTaskSpec.from_json(self.spec), root)
        assert self.task is not None
        return self.task


@dataclass
class Context:
    """A worker's own task (its simulators) and live feature tracker (its encoder copy)."""

    task: Task
    features: Any = None


class Setup(abc.ABC):
    """What every worker builds its context from, once, and keeps across jobs and iterations: the
    one worker-state mechanism of rollouts, evaluation and benchmarks. ``local`` is this process's
    own context (used as it is); a worker gets the setup pickled and calls :meth:`build`."""

    def __init__(self, local: Any) -> None:
        self.key = uuid.uuid4().hex
        self.local = local

    @abc.abstractmethod
    def build(self) -> Any:
        """The worker's context, built in the worker."""


class WorkerSetup(Setup):
    """A worker's :class:`Context` from the task's recipe and the live features (the encoder travels
    by value). This process keeps the originals and uses them itself; the recipe is made only when
    the setup is sent."""

    def __init__(self, task: Task, features: Any = None) -> None:
        super().__init__(Context(task, features))
        self.features = features
        self._recipe: TaskRecipe | None = None

    @property
    def recipe(self) -> TaskRecipe:
        if self._recipe is None:
            assert self.local is not None
            self._recipe = TaskRecipe.of(self.local.task)
        return self._recipe

    def __getstate__(self) -> dict[str, Any]:
        return {"key": self.key, "recipe": self.recipe, "features": self.features}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.key, self._recipe, self.features = state["key"], state["recipe"], state["features"]
        self.local = None

    def build(self) -> Context:
        if self.features is not None:
            import torch

            torch.set_num_threads(1)  # one thread: the encoder's output then does not depend on the cores
        return Context(self.recipe.build(), self.features)


_CONTEXTS: dict[str, Any] = {}


def _context(key: str, setup: Setup | None) -> Any:
    """This worker's context of setup ``key`` (built from ``setup`` the first time it is sent); every
    context has the ``task`` whose simulators are closed when the next setup replaces it."""
    if key not in _CONTEXTS:
        if setup is None:
            raise RuntimeError(f"worker has no setup {key}")
        for old in list(_CONTEXTS.values()):  # one setup at a time: free the previous simulators
            old.task.close()
        _CONTEXTS.clear()
        _CONTEXTS[key] = setup.build()
    return _CONTEXTS[key]


def _call(fn: Callable[..., Any], args: tuple, key: str | None, setup: Setup | None) -> Any:
    """A job in a worker: ``fn(*args)``, or ``fn(context, *args)`` with a setup."""
    if key is None:
        return fn(*args)
    return fn(_context(key, setup), *args)


def _warm(context: Context, fn: Callable[[Context], Any] | None) -> None:
    """Build the context (and run ``fn`` on it, e.g. one reset and frame) before the first job."""
    if fn is not None:
        fn(context)


# -- executors -----------------------------------------------------------------------------------
class Executor:
    """Runs jobs on ``workers`` workers; :meth:`map` returns the results in job order."""

    workers: int = 1
    kind: str = "in-process"

    def map(self, fn: Callable[..., Any], jobs: Sequence[tuple], setup: Setup | None = None,
            on_result: OnResult | None = None) -> list[Any]:
        raise NotImplementedError

    def setup_for(self, task: Task, features: Any = None) -> WorkerSetup:
        """The setup of (``task``, ``features``) on these workers: one per pair, so a worker builds
        its context once for the whole stage."""
        setups = self.__dict__.setdefault("_setups", {})
        pair = (id(task), id(features))
        if pair not in setups:  # the setup holds both objects, so their ids stay theirs
            setups[pair] = WorkerSetup(task, features)
        return setups[pair]

    def prepare(self, setup: Setup, warm: Callable[[Context], Any] | None = None) -> None:
        """Have every worker build ``setup``'s context now (and run ``warm`` on it), in the
        background, so the first :meth:`map` does not wait for it."""

    def close(self) -> None:
        """End the workers (a closed executor runs nothing more)."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class InProcess(Executor):
    """This process, one job after another, on the caller's own task and encoder."""

    def setup_for(self, task: Task, features: Any = None) -> WorkerSetup:
        return WorkerSetup(task, features)  # nothing is sent: the originals are used as they are

    def map(self, fn: Callable[..., Any], jobs: Sequence[tuple], setup: Setup | None = None,
            on_result: OnResult | None = None) -> list[Any]:
        out = []
        for i, args in enumerate(jobs):
            out.append(fn(*args) if setup is None else fn(setup.local, *args))
            if on_result is not None:
                on_result(i, out[-1])
        return out


class _Workers(Executor):
    """Workers that each take one job at a time: a job goes to the first one free. A worker that
    has not been sent a setup yet gets it with its first job of that setup."""

    shares = False  # whether this process runs jobs too, beside its workers

    def __init__(self) -> None:
        self._handles: list[Any] = []
        self._installed: list[set[str]] = []
        self._pending: dict[int, int] = {}  # worker → jobs sent and not yet received (warm-ups)
        self._losses: dict[int, int] = {}  # job → workers it lost in this map

    # what a kind of worker provides
    def _submit(self, w: int, args: tuple) -> None:
        raise NotImplementedError

    def _ready(self, busy: Sequence[int], block: bool = True) -> list[int]:
        """Workers among ``busy`` with a result ready (with ``block``, waits until there is one)."""
        raise NotImplementedError

    def _receive(self, w: int) -> Any:
        raise NotImplementedError

    def _adopt(self, wait: bool = False) -> list[int]:
        """Workers that have come up since the last call (a kind that starts its workers in the
        background); with ``wait``, waits for them. Their warm-ups, if any, are pending already."""
        return []

    def _send(self, w: int, fn: Callable[..., Any], args: tuple, setup: Setup | None) -> None:
        key = None if setup is None else setup.key
        sent = None
        if setup is not None and key not in self._installed[w]:
            sent = setup
            self._installed[w] = {key}
        self._submit(w, (fn, args, key, sent))
        self._pending[w] = self._pending.get(w, 0) + 1

    def _collect(self, w: int) -> Any:
        self._pending[w] -= 1
        if not self._pending[w]:
            del self._pending[w]
        return self._receive(w)

    def prepare(self, setup: Setup, warm: Callable[[Context], Any] | None = None) -> None:
        for w in range(len(self._handles)):
            try:
                self._send(w, _warm, (warm,), setup)
            except _Lost as exc:  # its replacement gets the setup with its first job
                self._replace(w, exc.error, ())

    def _respawn(self, w: int) -> None:
        """Replace worker ``w``, whose process or actor ended, by a fresh one (sent the setup again)."""
        raise NotImplementedError

    def _replace(self, w: int, error: BaseException, jobs: Sequence[int]) -> None:
        """Worker ``w`` is lost: a fresh one takes its place; ``jobs`` (the ones it held) are counted
        as having lost a worker, and the error raised for one that lost :data:`RETRIES` + 1."""
        self._pending.pop(w, None)
        self._installed[w] = set()
        self._respawn(w)
        for i in jobs:
            self._losses[i] = self._losses.get(i, 0) + 1
            if self._losses[i] > RETRIES:
                raise type(error)(f"{error}; job {i} lost {self._losses[i]} workers, so it is not tried again") \
                    from None
        then = "its job runs again on a fresh worker" if jobs else "a fresh worker takes its place"
        log(f"warning: {error}; {then}")

    def _depth(self, left: int) -> int:
        """Jobs a worker may hold with ``left`` jobs still queued: two while there are more than two
        per worker, so that a worker's next job is already there when it finishes one (with this
        process sharing, its result waits until this process's own job ends); one towards the end,
        so that no worker holds the last jobs while the others have none."""
        return 2 if left > 2 * len(self._handles) else 1

    def map(self, fn: Callable[..., Any], jobs: Sequence[tuple], setup: Setup | None = None,
            on_result: OnResult | None = None) -> list[Any]:
        """Every job's result, in job order. A job whose worker ends while it holds it (killed, out of
        memory, a crash in C code) runs again on a fresh worker, up to :data:`RETRIES` times: a job's
        outcome depends only on its arguments, so the results are those of an undisturbed run."""
        results: list[Any] = [None] * len(jobs)
        queue = deque(range(len(jobs)))
        self._adopt(wait=not self.shares)  # without this process's help, the jobs need the workers
        running: dict[int, deque[int | None]] = {w: deque([None] * n) for w, n in self._pending.items()}
        failure: BaseException | None = None
        self._losses = {}

        def feed(w: int) -> None:
            while queue and len(running.get(w, ())) < self._depth(len(queue)):
                i = queue.popleft()
                running.setdefault(w, deque()).append(i)
                try:
                    self._send(w, fn, jobs[i], setup)
                except _Lost as exc:  # it ended between jobs: its replacement takes the job
                    return lost(w, exc)

        def lost(w: int, exc: _Lost) -> None:
            held = [j for j in running.pop(w, ()) if j is not None]
            self._replace(w, exc.error, held if failure is None else ())
            if failure is None:
                queue.extendleft(reversed(held))
            if queue:
                feed(w)

        def done(i: int, value: Any) -> None:
            results[i] = value
            if on_result is not None:
                on_result(i, value)

        def joined() -> None:  # workers that came up meanwhile: fed once their warm-up is back
            for w in self._adopt():
                if w in self._pending:
                    running[w] = deque([None] * self._pending[w])
                elif queue and failure is None:
                    feed(w)

        def held() -> bool:  # a job of this map is out on a worker (a warm-up is not waited for)
            return any(i is not None for q in running.values() for i in q)

        for w in range(len(self._handles)):
            if queue and w not in running:
                feed(w)
        while held() or (queue and (self.shares or running)):
            if self.shares and queue:  # this process takes the next job while the workers run theirs
                i = queue.popleft()
                try:
                    done(i, fn(*jobs[i]) if setup is None else fn(setup.local, *jobs[i]))
                except BaseException as exc:  # noqa: BLE001 - raised once every worker is drained
                    failure = failure or exc
                    queue.clear()
                joined()
                if not running or not (queue or held()):
                    continue
            for w in self._ready(list(running), block=not (self.shares and queue)):
                try:
                    value = self._collect(w)
                except _Lost as exc:
                    lost(w, exc)
                    continue
                except BaseException as exc:  # noqa: BLE001 - raised once every worker is drained
                    failure, value = failure or exc, _FAILED
                    queue.clear()
                i = running[w].popleft()
                if not running[w]:
                    del running[w]
                if i is not None and value is not _FAILED:
                    done(i, value)
                if queue and None not in running.get(w, ()):
                    feed(w)
        if failure is not None:
            raise failure
        if queue:
            raise RuntimeError(f"{self.kind}: no worker to run {len(queue)} of {len(jobs)} jobs")
        return results


class _Lost(Exception):
    """A worker that cannot be waited for any more (its process or actor ended)."""

    def __init__(self, error: BaseException) -> None:
        super().__init__(str(error))
        self.error = error


class LocalPool(_Workers):
    """``workers`` processes on this machine (:class:`gcl.processes.WorkerProcess`); with ``share``
    this process is one of them (``workers − 1`` are started), running jobs on its own task and
    encoder between handing jobs to the others, so it does not sit idle and one start-up is saved."""

    kind = "processes"

    def __init__(self, workers: int, share: bool = False) -> None:
        super().__init__()
        self.workers = int(workers)
        self.shares = bool(share) and self.workers > 1
        self._handles = [WorkerProcess() for _ in range(self.workers - self.shares)]
        self._installed = [set() for _ in self._handles]

    def _submit(self, w: int, args: tuple) -> None:
        from gcl.processes import WorkerDied

        try:
            self._handles[w].send(_call, *args)
        except WorkerDied as exc:
            raise _Lost(exc) from None

    def _respawn(self, w: int) -> None:
        self._handles[w].close(wait=False)
        self._handles[w] = WorkerProcess()

    def _ready(self, busy: Sequence[int], block: bool = True) -> list[int]:
        ready = wait_any([self._handles[w] for w in busy], None if block else 0)
        return [w for w in busy if self._handles[w] in ready]

    def _receive(self, w: int) -> Any:
        from gcl.processes import WorkerDied

        try:
            return self._handles[w].receive()
        except WorkerDied as exc:
            raise _Lost(exc) from None

    def close(self) -> None:
        for w, handle in enumerate(self._handles):
            handle.close(wait=w not in self._pending)  # one still on a job (Ctrl-C, an error) is ended
        self._handles = []
        self.workers = 0


def import_ray() -> Any:
    """``import ray``, or one line saying how to install it."""
    try:
        import ray
    except ImportError:
        raise UserError("ray_address: Ray is not installed; install the extra: "
                        "pip install 'gcl-pipeline[ray]' (or run without --ray-address)") from None
    return ray


class _RayWorker:
    """A Ray actor holding one worker's context, like a :class:`LocalPool` process."""

    def __init__(self) -> None:
        worker_init(None)  # Ray ends its actors with the driver

    def run(self, fn: Callable[..., Any], args: tuple, key: str | None, setup: Setup | None) -> Any:
        fault_point("worker:job")
        return _call(fn, args, key, setup)


def _up() -> None:
    """The job that tells an actor has come up, when there is no setup to warm."""


class RayPool(_Workers):
    """``workers`` Ray actors of one CPU each, on a local Ray (``local``) or a cluster's nodes; with
    ``share`` this process is one of the ``workers`` (``workers − 1`` actors), as in :class:`LocalPool`.

    Ray starts in the background (``ray.init`` takes seconds): until the actors are up, this
    process runs the jobs itself when it shares, and a :meth:`map` that does not share waits for
    them. A job's outcome depends only on its arguments, so which worker runs it changes nothing.
    The actors are created once and live until :meth:`close`; each gets the setup (task, encoder)
    once, with its first job, and then only the jobs' own arguments.

    The nodes need this package installed (the same version) and, for evaluation, the run folder
    and the output at the same paths (a shared filesystem); training sends the task and encoder
    to the actors by value."""

    kind = "ray"

    def __init__(self, address: str, workers: int | None, jobs: int | None = None, share: bool = False) -> None:
        super().__init__()
        self._ray = import_ray()
        self._address = address
        self._started = False  # whether this pool started Ray (and so shuts it down)
        self._actor: Any = None
        self._refs: dict[int, deque[Any]] = {}
        if workers is None and address == RAY_LOCAL:
            workers = max(1, min(os.cpu_count() or 1, jobs) if jobs else os.cpu_count() or 1)
        self.shares = bool(share) and (workers is None or int(workers) > 1)
        self.workers = int(workers) if workers is not None else 0  # a cluster's: known once Ray is up
        self._lock = threading.Lock()
        self._prepared: tuple[Setup, Callable[[Context], Any] | None] | None = None
        self._arrived: list[tuple[Any, Any, str | None]] = []  # (actor, its first call's ref, the setup key it sent)
        self._adopted = False
        self._error: BaseException | None = None
        self._up = threading.Event()  # the start has finished, with actors or with an error
        self._stop = threading.Event()
        # the thread that starts Ray lives until close: Ray's processes are made to die with the
        # thread that started them (PR_SET_PDEATHSIG), not merely with this process
        self._thread = threading.Thread(target=self._start, args=(workers, jobs), daemon=True, name="ray-start")
        self._thread.start()

    def _start(self, workers: int | None, jobs: int | None) -> None:
        ray = self._ray
        try:
            if not ray.is_initialized():
                try:
                    if self._address == RAY_LOCAL:
                        # one CPU per actor: Ray then prestarts no idle worker processes beside them;
                        # niceness 0, as the pool's processes: at Ray's default (15) the actors yield to
                        # every other process, and on a busy machine run at a fraction of their speed
                        ray.init(num_cpus=max(1, int(workers or 1) - self.shares), include_dashboard=False,
                                 logging_level="error", log_to_driver=False,
                                 _system_config={"worker_niceness": 0})
                    else:
                        ray.init(address=self._address, logging_level="error", log_to_driver=False)
                except (ConnectionError, RuntimeError, ValueError) as exc:
                    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                    raise UserError(f"ray_address: {self._address}: cannot start or join Ray: {first}") from None
                self._started = True
            if workers is None:
                cpus = int(ray.cluster_resources().get("CPU", 1))
                workers = max(1, min(cpus, jobs) if jobs else cpus)
            count = max(1, int(workers) - self.shares)
            self._actor = ray.remote(num_cpus=1)(_RayWorker)
            with self._lock:  # prepare() may run meanwhile: the actors warm up on what it asked for
                for _ in range(count):
                    handle = self._actor.remote()
                    setup, warm = self._prepared or (None, None)
                    key = None if setup is None else setup.key
                    first = handle.run.remote(_warm, (warm,), key, setup) if setup is not None else \
                        handle.run.remote(_up, (), None, None)
                    self._arrived.append((handle, first, key))
        except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread by _adopt
            self._error = exc
        finally:
            self._up.set()
        if self._started:
            self._stop.wait()

    def _adopt(self, wait: bool = False) -> list[int]:
        if self._adopted:
            return []
        if wait:
            self._up.wait()
        elif not self._up.is_set():
            return []
        self._adopted = True
        if self._error is not None:
            raise self._error
        new = []
        with self._lock:
            for handle, first, key in self._arrived:
                w = len(self._handles)
                self._handles.append(handle)
                self._installed.append(set() if key is None else {key})
                self._refs[w] = deque([first])
                self._pending[w] = 1  # its warm-up (or _up): the worker is fed once it is back
                new.append(w)
            self._arrived = []
        self.workers = len(self._handles) + self.shares
        return new

    def prepare(self, setup: Setup, warm: Callable[[Context], Any] | None = None) -> None:
        with self._lock:  # actors not created yet warm up on it as their first call
            self._prepared = (setup, warm)
        super().prepare(setup, warm)

    def _submit(self, w: int, args: tuple) -> None:
        self._refs.setdefault(w, deque()).append(self._handles[w].run.remote(*args))

    def _respawn(self, w: int) -> None:
        with contextlib.suppress(Exception):
            self._ray.kill(self._handles[w])
        self._handles[w] = self._actor.remote()
        self._refs[w] = deque()

    def _ready(self, busy: Sequence[int], block: bool = True) -> list[int]:
        heads = {self._refs[w][0]: w for w in busy}
        done, _ = self._ray.wait(list(heads), num_returns=len(heads) if not block else 1,
                                 timeout=None if block else 0)
        return [heads[r] for r in done]

    def _receive(self, w: int) -> Any:
        ref = self._refs[w].popleft()
        try:
            return self._ray.get(ref)
        except self._ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None)
            raise (cause if isinstance(cause, BaseException) else exc) from None
        except self._ray.exceptions.RayActorError as exc:
            why = (str(exc).strip().splitlines() or [type(exc).__name__])[0].split(" Worker exit detail")[0]
            raise _Lost(RuntimeError(f"Ray worker {w} ended while it held a job: {why}")) from None

    def close(self) -> None:
        self._up.wait()  # a start under way is waited for, so that what it started is ended too
        with self._lock:
            handles, self._arrived = self._handles + [a[0] for a in self._arrived], []
        for handle in handles:
            with contextlib.suppress(Exception):
                self._ray.kill(handle)
        self._handles = []
        self.workers = 0
        if self._started:
            self._ray.shutdown()  # before the start thread ends: its end would kill Ray's processes
            self._started = False
        self._stop.set()
        self._thread.join()


def default_workers(jobs: int) -> int:
    """The machine's cores, at most ``jobs`` (a stage's unit of work: a condition's sample batch)."""
    return max(1, min(os.cpu_count() or 1, int(jobs)))


def open_executor(workers: int | None, ray_address: str | None = None, jobs: int | None = None,
                  share: bool = False) -> Executor:
    """The executor for ``workers`` (None: :func:`default_workers` of ``jobs``; on Ray, the
    cluster's CPUs, at most ``jobs``) and ``ray_address`` (None: this machine); with ``share``
    this process counts as one of the local workers (:class:`LocalPool`)."""
    if ray_address:
        return RayPool(ray_address, workers, jobs, share=share)
    n = int(workers) if workers is not None else default_workers(jobs or 1)
    return InProcess() if n <= 1 else LocalPool(n, share=share)


# -- the active executor -------------------------------------------------------------------------
_IN_PROCESS = InProcess()
_ACTIVE: list[Executor] = []


def current() -> Executor:
    """The executor a stage made active with :func:`using`; this process when none is."""
    return _ACTIVE[-1] if _ACTIVE else _IN_PROCESS


@contextlib.contextmanager
def using(executor: Executor) -> Iterator[Executor]:
    """Make ``executor`` the active one inside the block."""
    _ACTIVE.append(executor)
    try:
        yield executor
    finally:
        _ACTIVE.remove(executor)


_RAY_ADDRESS = re.compile(r"(ray://)?[A-Za-z0-9._-]+:\d{1,5}")


def parse_ray_address(value: Any) -> str | None:
    """``local``, ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT`` (the ``train.ray_address`` values)."""
    if value is None:
        return None
    text = str(value).strip()
    if text in (RAY_LOCAL, "auto") or _RAY_ADDRESS.fullmatch(text):
        return text
    raise ValueError(f"{value!r}: expected local, auto, HOST:PORT or ray://HOST:PORT")
