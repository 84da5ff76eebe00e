"""Campaign episodes of the 7-joint arm with no armature: the Panda's episodes on the Gen3's scenario."""

from __future__ import annotations

from pathlib import Path

from ..scenarios import GEN3_MODEL, Gen3Config, gen3
from .panda_randomizer import PandaRandomizer


class Gen3Randomizer(PandaRandomizer):
    """The 7-joint arm with no armature: truth (mass, three dampings) and estimate in the config's box, a
    start within :attr:`start_width` of ``config.initial_q`` in every joint (inside the limited joints'
    ranges; joints 1, 3, 5 and 7 are continuous), and 0.01 inside every barrier), the sinusoids' common phase
    and amplitude (x0.8 .. x1.2), optionally the scale-free gain ``icl_rate``."""

    name = "gen3"
    scenario = staticmethod(gen3)  # type: ignore[assignment]  # (it takes a Gen3Config, the config this randomizer holds)

    def __init__(self, config: Gen3Config = Gen3Config(), model: str | Path = GEN3_MODEL) -> None:
        super().__init__(config, model)
