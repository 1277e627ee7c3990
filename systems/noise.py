"""Sensor-noise seeds through the Drake context: the noise generators of the symbolic sensor blocks (IMU white
noise and bias walk, camera centroid noise; ``systems.comm.gaussian_noise_expressions``) restarted from another
seed in a context, without rebuilding the blocks."""

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import SymbolicVectorSystem

from systems.comm import lcg_seeds

_NOISE_STREAMS: dict[int, tuple] = {}
"""id(system) -> (system, [(state offset, seed, start, count), ...]) of the generators in its discrete state."""


def last_symbolic_system(builder: DiagramBuilder):
    """The ``SymbolicVectorSystem`` most recently added to ``builder`` (what ``add_symbolic_block`` just added)."""
    return [s for s in builder.GetSystems() if isinstance(s, SymbolicVectorSystem)][-1]


def register_noise_streams(system, offset: int, seed: int, count: int, start: int = 0) -> None:
    """Record that ``system``'s discrete state [offset, offset + count) holds the generators of
    ``gaussian_noise_expressions`` built on ``lcg_seeds(seed, start + count)[start:]``, so that ``reseed_noise``
    can restart them from another seed through the context, without rebuilding the block."""
    _NOISE_STREAMS.setdefault(id(system), (system, []))[1].append((offset, seed, start, count))


def _leaf_systems(diagram: Diagram):
    for system in diagram.GetSystems():
        if isinstance(system, Diagram):
            yield from _leaf_systems(system)
        else:
            yield system


def reseed_noise(diagram: Diagram, root_context, shift: int) -> int:
    """Restart every registered noise generator in ``diagram`` as if its block had been built with its seed plus
    ``shift`` (the run's seed changes by ``shift``); returns how many generator streams were set.

    A generator's state is stored as an offset from the seed baked into the block's expressions, so setting it
    to (new seed - baked seed) makes the block draw exactly the sequence a block built on the new seed draws
    (integers below 2^31: every sum and product is exact in double precision)."""
    if shift == 0:
        return 0
    streams = 0
    for system in _leaf_systems(diagram):
        entry = _NOISE_STREAMS.get(id(system))
        if entry is None or entry[0] is not system:
            continue
        context = system.GetMyMutableContextFromRoot(root_context)
        x = context.get_discrete_state_vector().CopyToVector()
        for offset, seed, start, count in entry[1]:
            baked = lcg_seeds(seed, start + count)[start:]
            wanted = lcg_seeds(seed + shift, start + count)[start:]
            x[offset:offset + count] = np.subtract(wanted, baked)
            streams += count
        context.SetDiscreteState(x)
    return streams
