"""Ray as the engine (`ecoassist evaluate|train --engine ray [--address …]`). Evaluation: the episodes of a
campaign as tasks on Ray actors, one plant per actor, exactly as the local pool's workers run them
(`evaluate.run_one`), so both engines give the same records. Without an address a local Ray is
started for the command, bound to 127.0.0.1, without dashboard, and shut down after it; with one,
the actors run on that cluster. Records stream back as they finish; an actor that dies (a crash in
the FMU) costs its episode, recorded as failed, and is replaced. Training: each seed a Ray task."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from ecoassist.errors import ConfigError
from ecoassist.pipelines.campaign import EpisodeSpec


class _EpisodeActor:
    def __init__(self, tmp_root: str | None, init_args: tuple) -> None:
        from ecoassist.pipelines import evaluate

        if tmp_root is not None and os.path.isdir(tmp_root):  # a local Ray: temp files where the driver removes them
            tempfile.tempdir = tempfile.mkdtemp(prefix=f"actor{os.getpid()}-", dir=tmp_root)
        evaluate._init_worker(*init_args)

    def run(self, ep: EpisodeSpec) -> dict:
        from ecoassist.pipelines import evaluate

        return evaluate.run_one(ep)


@contextmanager
def ray_session(n_workers: int, address: str | None) -> Iterator[tuple[object, str | None]]:
    """(the ray module, a temp root the driver removes, for a local Ray) for the command's duration: a
    local Ray on 127.0.0.1 without dashboard, or the cluster at `address`; shut down after."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--engine ray: Ray is not installed (pip install 'ray==2.61.0', as `make` does)") from None
    started = not ray.is_initialized()
    tmp_root = None
    if started:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if address:
            ray.init(address=address, log_to_driver=False, logging_level="ERROR")
        else:
            tmp_root = tempfile.mkdtemp(prefix="ecoassist-ray-")
            ray.init(num_cpus=n_workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                     log_to_driver=False, logging_level="ERROR")
    try:
        yield ray, tmp_root
    finally:
        if started:
            ray.shutdown()
        if tmp_root is not None:
            shutil.rmtree(tmp_root, ignore_errors=True)


def run_on_ray(todo: list[EpisodeSpec], n_workers: int, init_args: tuple, finish: Callable[[dict], None],
               address: str | None = None) -> None:
    from ecoassist.pipelines.evaluate import _crash_record

    with ray_session(n_workers, address) as (ray, tmp_root):
        from ray.exceptions import RayActorError

        actor_cls = ray.remote(num_cpus=1, max_restarts=0)(_EpisodeActor)
        actors: list = []
        try:
            actors = [actor_cls.remote(tmp_root, init_args) for _ in range(min(n_workers, len(todo)))]
            queue, running = list(todo), {}

            def submit(actor) -> None:
                ep = queue.pop(0)
                running[actor.run.remote(ep)] = (actor, ep)

            for actor in actors:
                if queue:
                    submit(actor)
            while running:
                (ref,), _ = ray.wait(list(running), num_returns=1)
                actor, ep = running.pop(ref)
                try:
                    rec = ray.get(ref)
                except RayActorError:  # the actor's process died with this episode: record it, replace the actor
                    rec = _crash_record(ep, None, 0.0)
                    actors.remove(actor)
                    actor = actor_cls.remote(tmp_root, init_args)
                    actors.append(actor)
                finish(rec)
                if queue:
                    submit(actor)
        finally:
            for actor in actors:
                ray.kill(actor)


def train_on_ray(cfg_json: str, run_dir: str, seeds: list[int], n_workers: int, total_steps: int | None,
                 resume: bool, address: str | None = None) -> list[dict]:
    """Each seed a Ray task (`train --engine ray`); on a cluster the run directory must be on storage
    every node sees."""
    from ecoassist.pipelines.train import _train_in_worker

    with ray_session(n_workers, address) as (ray, _):
        task = ray.remote(num_cpus=1, max_retries=0)(_train_in_worker)
        return ray.get([task.remote(cfg_json, run_dir, s, total_steps, resume) for s in seeds])
