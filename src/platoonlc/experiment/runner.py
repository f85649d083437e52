"""The paired benchmark: every (scene, strategy) run, on local worker processes or on Ray.

Runs are independent and deterministic (the simulation has no hidden randomness), so the
order in which workers finish does not change any result. Each finished run is stored at
once (:mod:`platoonlc.experiment.store`); ``resume`` skips the runs already stored. A run
that fails (an exception, or a worker process that dies) is stored as an error row and the
benchmark goes on; ``resume`` runs it again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pickle
import socket
import sys
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from platoonlc import __version__, progress
from platoonlc.config import Config
from platoonlc.errors import ConfigError, PlatoonLCWarning
from platoonlc.experiment.store import ResultStore, pack_inputs
from platoonlc.scenarios.scene import Scene
from platoonlc.simulation.record import SAVED, RunRecord, run_file_name
from platoonlc.simulation.tracks import write_parquet

BACKENDS = ("local", "ray")
#: How long ``check_ray_address`` waits for a cluster to answer [s].
RAY_CONNECT_TIMEOUT_S = 5.0


def check_ray_address(address: str) -> None:
    """Raise ConfigError, in one line, unless something listens at the Ray cluster address
    ``HOST:PORT`` (or ``ray://HOST:PORT``; ``auto`` is left to Ray). ``ray.init`` itself
    keeps retrying an address where nothing answers for minutes."""
    if address == "auto":
        return
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(f"--ray-address {address!r}: expected HOST:PORT (or auto)")
    try:
        socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise ConfigError(f"--ray-address {address}: no Ray cluster answers there "
                          f"({exc.strerror or exc})") from None


@dataclass(frozen=True)
class Job:
    """One run: a scene (by its index in the scene list) and a strategy."""

    index: int
    strategy: str


def run_job(scene_dict: dict, strategy: str, cfg: Config,
            save_trajectories: bool = False) -> tuple[dict, bytes, bytes | None]:
    """Simulate one (scene, strategy) pair (a worker's task): its summary, its packed CAV
    input trajectory (:func:`platoonlc.experiment.store.pack_inputs`) and, if asked, its
    trajectories as Parquet bytes (:mod:`platoonlc.simulation.tracks`; the parent writes
    them)."""
    from platoonlc.simulation.simulator import simulate

    scene = Scene.from_dict(scene_dict)
    try:
        result = simulate(scene, strategy, cfg)
    except Exception as exc:
        # An error the worker cannot send back as it is (libsumo's are not picklable)
        # goes back as its text, so that the store records what failed.
        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001 (whatever pickling raises)
            raise RuntimeError(_error_text(exc)) from None
        raise
    tracks = None
    if save_trajectories:
        s = result.summary
        tracks = RunRecord(result.log, scene.road(cfg.road), f"{scene.id}: {strategy}",
                           s.facilitator, s.completion_time_s).parquet()
    return result.summary.to_dict(), pack_inputs(result.cav_inputs), tracks


def fingerprint(scenes: list[Scene], cfg: Config) -> str:
    """Hash of everything the results depend on: the package version, the scenes, the
    config."""
    h = hashlib.sha256(f"platoonlc {__version__}".encode())
    for s in scenes:
        h.update(json.dumps(s.to_dict(), sort_keys=True).encode())
    h.update(json.dumps(cfg.to_dict(), sort_keys=True, default=str).encode())
    return h.hexdigest()


#: Error message of the runs in flight when a worker process died.
WORKER_DIED = "its worker process died (killed by the operating system, e.g. out of memory)"


def _error_text(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


#: Linux's prctl option that sends a process a signal when its parent dies.
PR_SET_PDEATHSIG = 1
#: How often a worker without prctl looks whether its parent is still there [s].
PARENT_POLL_S = 1.0


def _die_with_parent(parent: int) -> None:
    """A worker's initializer: end the worker when the benchmark process that started it
    dies (SIGKILL included), instead of running on as an orphan that holds the parent's
    output open. On Linux the kernel sends it SIGKILL (prctl PR_SET_PDEATHSIG); elsewhere
    a daemon thread looks for the parent every PARENT_POLL_S."""
    import ctypes
    import ctypes.util
    import signal
    import threading
    import time

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        armed = False
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(PARENT_POLL_S)
            os._exit(1)
        threading.Thread(target=watch, daemon=True).start()


#: Environment of the worker processes: one thread for the BLAS libraries (numpy's
#: OpenBLAS and CasADi's, which IPOPT's MUMPS uses) unless the user set it. The workers
#: are the parallelism; on the planner's problem sizes a second BLAS thread beside each
#: computes nothing and only spins (numpy's: about 1 % of a run's CPU on top of its wall
#: time; CasADi's: no difference in IPOPT's time, measured in one process).
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1"}


@contextlib.contextmanager
def _worker_env() -> Iterator[None]:
    """Set WORKER_ENV (where the user has not) while the workers are started: a spawned
    process takes the environment of its parent at its start, before it loads numpy."""
    added = [k for k in WORKER_ENV if k not in os.environ]
    os.environ.update({k: WORKER_ENV[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _local(jobs: list[Job], scenes: list[Scene], cfg: Config, workers: int,
           on_done: Callable[[Job, tuple], None],
           on_error: Callable[[Job, str], None], save: bool = False) -> None:
    """Run ``jobs`` on worker processes. A run that raises is an error row; a worker that
    dies breaks the pool, so the runs in flight become error rows and a fresh pool takes
    the rest."""
    todo = deque(jobs)
    while _pool_round(todo, scenes, cfg, workers, on_done, on_error, save):
        pass


def _pool_round(todo: deque, scenes: list[Scene], cfg: Config, workers: int, on_done,
                on_error, save: bool = False) -> bool:
    """Run the jobs of the queue ``todo`` on one pool; True if a worker died (the jobs
    left in ``todo`` want a fresh pool)."""
    # No more workers than runs: each worker costs a process start and its own solvers.
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo))),
                               mp_context=get_context("spawn"),
                               initializer=_die_with_parent, initargs=(os.getpid(),))
    try:
        with _worker_env():  # the pool starts its workers on the first jobs
            broken = _drain(pool, todo, scenes, cfg, workers, on_done, on_error, save)
    except BaseException:  # Ctrl-C, SIGTERM, a store that cannot take a run: stop now
        _stop_now(pool)
        raise
    pool.shutdown(wait=True)
    return broken


def _stop_now(pool: ProcessPoolExecutor) -> None:
    """End a pool at once: its workers are terminated mid-run (nothing of an unfinished run
    is stored), instead of the executor waiting for the runs in flight to finish."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.join(timeout=STOP_JOIN_S)


#: How long a terminated worker is waited for [s].
STOP_JOIN_S = 5.0


def _drain(pool: ProcessPoolExecutor, todo: deque, scenes: list[Scene], cfg: Config,
           workers: int, on_done, on_error, save: bool) -> bool:
    """Run the jobs of ``todo`` on ``pool``; True if a worker died."""
    broken = False
    running = {}

    def submit() -> bool:
        """Hand the next job to the pool; False if the pool broke (the job goes back)."""
        if not todo:
            return True
        job = todo.popleft()
        try:
            running[pool.submit(run_job, scenes[job.index].to_dict(), job.strategy,
                                cfg, save)] = job
        except BrokenProcessPool:  # a worker died since the last result came in
            todo.appendleft(job)
            return False
        return True

    for _ in range(2 * workers):
        if not submit():
            broken = True
            break
    while running:
        finished, _ = wait(running, return_when=FIRST_COMPLETED)
        for fut in finished:
            job = running.pop(fut)
            try:
                result = fut.result()
            except BrokenProcessPool:
                broken = True
                on_error(job, WORKER_DIED)
                continue
            except Exception as exc:  # noqa: BLE001 - any failure of one run
                on_error(job, _error_text(exc))
            else:
                on_done(job, result)
            if not broken and not submit():
                broken = True
    return broken


def require_ray():
    """The ``ray`` module, or a ConfigError naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray needs Ray: pip install 'platoonlc[ray]'") from None
    return ray


def _ray(jobs: list[Job], scenes: list[Scene], cfg: Config, workers: int,
         address: str | None, on_done: Callable[[Job, tuple], None],
         on_error: Callable[[Job, str], None], save: bool = False) -> None:
    ray = require_ray()
    started = False
    if not ray.is_initialized():
        if address:
            try:
                ray.init(address=address, log_to_driver=False)
            except ConnectionError as exc:
                hint = ("" if os.environ.get("RAY_AUTH_MODE") else
                        "; a cluster with token authentication (the default of recent Ray) "
                        "needs RAY_AUTH_MODE=token and its token in the environment")
                raise ConfigError(f"--ray-address {address}: {exc}{hint}") from None
        else:
            ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(run_job)
        cfg_ref = ray.put(cfg)
        pending = {}
        todo = iter(jobs)

        def submit() -> bool:
            job = next(todo, None)
            if job is None:
                return False
            ref = remote.remote(scenes[job.index].to_dict(), job.strategy, cfg_ref, save)
            pending[ref] = job
            return True

        for _ in range(2 * workers):
            if not submit():
                break
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a task error or a dead worker
                    on_error(job, _error_text(exc))
                else:
                    on_done(job, result)
                submit()
    finally:
        if started:
            ray.shutdown()


def _warn_if_fallback(cfg: Config) -> None:
    """Warn where the fast backend's QPs will go to CasADi's HPIPM plugin because the native
    QP path cannot be used here (planner.qp_solver ``auto``): LC_feasible admits fewer lane
    changes with the plugin, so the results are not the native path's (docs/results.md)."""
    if cfg.planner.solver != "fast" or cfg.planner.qp_solver != "auto":
        return
    from platoonlc.planning import hpipm

    reason = hpipm.unavailable_reason()
    if reason is not None:
        warnings.warn(f"the native QP path is {reason}: CasADi's HPIPM plugin solves the "
                      f"QPs, and LC_feasible admits fewer lane changes with it "
                      f"(docs/results.md, 'Known, left open')", PlatoonLCWarning,
                      stacklevel=3)


def run_benchmark(scenes: list[Scene], strategies: Iterable[str], cfg: Config, out: Path,
                  workers: int = 1, backend: str = "local", resume: bool = False,
                  ray_address: str | None = None, show_progress: bool = True,
                  save_trajectories: bool = False) -> ResultStore:
    """Run every missing (scene, strategy) pair and store it; returns the open store. With
    ``save_trajectories`` every run's trajectories go to ``out/trajectories/`` as Parquet
    (:func:`platoonlc.simulation.record.run_file_name`)."""
    if backend not in BACKENDS:
        raise ConfigError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    cpus = os.cpu_count() or 1
    if backend == "local" and workers > cpus:
        warnings.warn(f"--workers {workers} on {cpus} CPUs: the runs share the cores (each "
                      f"takes longer, the whole no less) and every worker holds its own "
                      f"solvers in memory", PlatoonLCWarning, stacklevel=2)
    if ray_address is not None:
        # Checked before the store is opened, so a bad address writes nothing.
        if backend != "ray":
            raise ConfigError("--ray-address needs --backend ray")
        check_ray_address(ray_address)
    if backend == "ray":
        require_ray()  # before the store is opened: a missing extra writes nothing
    strategies = list(strategies)
    store = ResultStore.open(out, fingerprint(scenes, cfg), resume)
    # What the runs were made with, for compare (the fingerprint only says whether).
    store.set_meta("version", __version__)
    store.set_meta("config", json.dumps(cfg.to_dict(), sort_keys=True, default=str))
    done = store.done()
    jobs = [Job(i, s) for i in range(len(scenes)) for s in strategies if (i, s) not in done]
    total = len(scenes) * len(strategies)
    if done:
        print(f"resuming: {total - len(jobs)} of {total} runs already stored, "
              f"{len(jobs)} to run", file=sys.stderr)
    bar = progress.bar(total=total, initial=total - len(jobs), unit="run", desc="benchmark",
                       show=show_progress, smoothing=0.05)

    if save_trajectories:
        (out / SAVED).mkdir(exist_ok=True)

    def on_done(job: Job, result: tuple) -> None:
        summary, inputs, tracks = result
        if tracks is not None:  # before the row: a stored run always has its file
            write_parquet(out / SAVED / run_file_name(scenes[job.index].id, job.strategy),
                          tracks)
        store.add(job.index, scenes[job.index].id, job.strategy, summary, inputs)
        bar.update(1)

    def on_error(job: Job, message: str) -> None:
        store.add_error(job.index, scenes[job.index].id, job.strategy, message)
        bar.update(1)

    try:
        if jobs:
            if backend == "local":
                _warn_if_fallback(cfg)
                _local(jobs, scenes, cfg, workers, on_done, on_error, save_trajectories)
            else:
                _ray(jobs, scenes, cfg, workers, ray_address, on_done, on_error,
                     save_trajectories)
    finally:
        bar.close()
    return store
