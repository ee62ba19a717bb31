"""Random streams: every draw of a run comes from a generator seeded by (seed, stream).

Episode t of a run draws from stream t; the other consumers have streams of their own,
far from any episode index, so that adding a consumer never shifts another's draws (and
a resumed run ends with the same numbers as an uninterrupted one).
"""

from __future__ import annotations

import numpy as np
import torch

ORACLE_STREAM = 10**6  # the oracle pi*'s draws
INIT_STREAM = 10**6 + 1  # the initial policies' parameters
WARMUP_STREAM = 10**6 + 2  # the warm-up's random actions, starts and noise (data D_0)
SELECTION_STREAM = 10**6 + 3  # the noise on which pi* is picked among several solves
AUDIT_STREAM = 2 * 10**6  # the lemma audits' draws
TRAJECTORY_STREAM = 3 * 10**6  # the worst-case trajectory of a finished run
SWITCH_STREAM = 4 * 10**6  # + t: the draw confirming a switch of comparator after episode t + 1


def generator(seed: int, stream: int) -> torch.Generator:
    """A torch generator for (seed, stream), via numpy's SeedSequence.

    Args:
        seed: the run's seed.
        stream: which consumer draws (an episode index, or one of this module's streams).

    Returns:
        A CPU generator whose state depends on both numbers only.
    """
    state = np.random.SeedSequence([seed, stream]).generate_state(1, dtype=np.uint64)[0]
    return torch.Generator().manual_seed(int(state % (2**63)))
