"""Run the engine and keep every run's particle cloud at every schedule entry (for Foxglove).

``run_batch`` returns particles only at a few iterations after each hijack (the snapshots of
Fig. 6). The Foxglove file shows the cloud at every step, so this drives :class:`Engine` one
entry at a time and copies each run's active particles back after the entry (after its
resampling, i.e. the set the next entry starts from; at a hijack entry that is iteration 1 of
the snapshots). The runs themselves are untouched: a run's random numbers depend only on its
seed, so the results equal ``run_batch``'s for the same specs (tested).

The copy costs one device-to-host transfer per entry, so this is for the few runs that are
visualised, not for sweeps.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from magslam_warp.engine import Engine, bytes_per_run, resolve_device
from magslam_warp.engine.batch import default_max_bytes, max_runs_per_chunk, plan_chunks
from magslam_warp.engine.runs import resolve_runs
from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording


def run_with_particles(recording: Recording, config, specs: Sequence, *, device: str = "auto",
                       keep_maps: bool = True, max_bytes: int | None = None,
                       progress: Callable[[int, int], None] | None = None
                       ) -> tuple[list, list[list[np.ndarray]]]:
    """Run ``specs`` and return their results and, per run, one particle cloud per schedule entry.

    Args:
        recording: The recording.
        config: The engine's ``FilterConfig``.
        specs: ``RunSpec`` s without forks (``fork_of`` None).
        device: ``"auto"``, ``"cpu"`` or ``"cuda:N"``.
        keep_maps: Return the final maps (as ``run_batch(keep_maps=True)``).
        max_bytes: Device memory per engine chunk [bytes]; default the engine's budget.
        progress: Called as ``progress(done, total)`` in run-entries.

    Returns:
        ``(results, clouds)``: ``results[i]`` the ``RunResult`` of ``specs[i]``; ``clouds[i][e]``
        the particles (x [m], y [m], yaw [rad]) of run ``i`` after schedule entry ``e``,
        float32 (n_e, 3).
    """
    specs = list(specs)
    if not specs:
        return [], []
    for spec in specs:
        if spec.fork_of is not None:
            raise MagslamError("run_with_particles: forks are not supported; give each run its full schedule")
    resolved = resolve_runs(recording, specs)
    dev = resolve_device(device)
    budget = default_max_bytes(dev) if max_bytes is None else int(max_bytes)
    entries = max(r.schedule.size for r in resolved)
    per_run = bytes_per_run(recording, config, entries, device=dev)
    total = sum(r.schedule.size for r in resolved)
    results: list = [None] * len(specs)
    clouds: list[list[np.ndarray]] = [[] for _ in specs]
    done = 0
    cap = max_runs_per_chunk(recording, config, dev)
    for chunk in plan_chunks([[i] for i in range(len(specs))], per_run, budget, cap):
        engine = Engine(recording, config, [specs[i] for i in chunk], device=dev, keep_maps=keep_maps,
                        resolved=[resolved[i] for i in chunk])
        lengths = [resolved[i].schedule.size for i in chunk]
        every = max(1, engine.entries // 100)
        while engine.entry_index < engine.entries:
            entry = engine.entry_index
            engine.step()
            particles = engine.state.particles.numpy()
            counts = engine.state.n_active.numpy()
            for local, i in enumerate(chunk):
                if entry < lengths[local]:
                    clouds[i].append(np.array(particles[local, :counts[local]], dtype=np.float32))
                    done += 1
            if progress is not None and (engine.entry_index % every == 0 or engine.entry_index == engine.entries):
                progress(done, total)
        for i, result in zip(chunk, engine.results()):
            result.spec = specs[i]
            results[i] = result
        del engine
    return results, clouds
