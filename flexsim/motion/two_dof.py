"""Two-degree-of-freedom controllers: a feedback controller with the reference shaping and
feedforward that go with it, as one controller.

A controller file's record may carry a ``two_dof`` block (:class:`TwoDof`): the *rule* by which
its reference is shaped and its feedforward computed for every move it is asked to make — the
shaper designed from the closed-loop poles of this very controller on the FEM of the arm it runs
(with the payload it carries) at the move's start or target, the rigid arm's inverse dynamics of the
shaped reference. ``flexsim run``, ``flexsim evaluate`` and the linear twin apply it; ``flexsim run
--shaper … --feedforward …`` overrides it; ``flexsim shape`` writes it into a copy of a file.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from flexsim.errors import SpecError

__all__ = ["TwoDof"]


@dataclass(frozen=True)
class TwoDof:
    """How a controller shapes its reference and feeds forward.

    Attributes
    ----------
    shaper : str
        ``"none"`` or a registered shaper (:data:`flexsim.motion_kinds.SHAPERS`: zv, zvd, zvdd, ei).
    shaper_modes : int
        Shape for this many of the slowest closed-loop modes (convolved).
    shaper_at : {"start", "target", "path"}
        The configuration whose closed-loop modes the shaper cancels; ``path``: those at the start,
        halfway and at the target (each distinct mode once), their shapers convolved — robust to
        the loop changing along the move.
    feedforward : str
        ``"none"`` or a registered feedforward (:data:`flexsim.motion_kinds.FEEDFORWARDS`):
        ``rigid``, the rigid arm's inverse-dynamics torque of the (shaped) reference.
    """

    shaper: str = "none"
    shaper_modes: int = 1
    shaper_at: str = "start"
    feedforward: str = "none"

    def __post_init__(self):
        from flexsim.motion_kinds import feedforward_choices, shaper_choices

        if self.shaper not in shaper_choices():
            raise SpecError(f"two_dof shaper {self.shaper!r}: one of {', '.join(shaper_choices())}")
        if isinstance(self.shaper_modes, bool) or not isinstance(self.shaper_modes, int) or self.shaper_modes < 1:
            raise SpecError(f"two_dof shaper_modes {self.shaper_modes!r}: a whole number >= 1")
        if self.shaper_at not in ("start", "target", "path"):
            raise SpecError(f"two_dof shaper_at {self.shaper_at!r}: 'start', 'target' or 'path'")
        if self.feedforward not in feedforward_choices():
            raise SpecError(f"two_dof feedforward {self.feedforward!r}: one of {', '.join(feedforward_choices())}")

    @property
    def active(self):
        return self.shaper != "none" or self.feedforward != "none"

    @classmethod
    def from_record(cls, record):
        """The record's ``two_dof`` block, or none of it."""
        block = (record or {}).get("two_dof") or {}
        unknown = set(block) - {"shaper", "shaper_modes", "shaper_at", "feedforward", "designed"}
        if unknown:
            raise SpecError(f"controller record two_dof: unknown keys {sorted(unknown)}; allowed: shaper, "
                            f"shaper_modes, shaper_at, feedforward")
        return cls(**{k: v for k, v in block.items() if k != "designed"})

    def to_dict(self):
        return asdict(self) | {"designed": "per move: the shaper from this controller's closed-loop poles on the "
                                           "FEM of the arm it runs (its payload known) at the move's "
                                           f"{self.shaper_at}; the feedforward from that arm's rigid model"}

    def apply(self, spec, K, reference, rate_hz, delay_samples=0):
        """(reference, feedforward or None) for one move: ``reference`` shaped for the closed loop
        of ``K`` on ``spec``'s FEM, and the rigid feedforward of what results."""
        if self.shaper != "none":
            if not hasattr(K, "A"):
                raise SpecError(f"shaper {self.shaper}: designed on the closed loop's linear model; this controller "
                                f"is a control law without one")
            from flexsim.motion.shaping import ShapedReference, closed_loop_modes, design_shaper

            Kss = K.to_statespace() if hasattr(K, "to_statespace") else K
            a, b = np.asarray(reference.start_rad), np.asarray(reference.target_rad)
            where = {"start": [a], "target": [b], "path": [a, (a + b) / 2, b]}[self.shaper_at]
            modes = []
            for at in where:                # the same mode twice (the arm depends on cos θ2): once
                for w, z in closed_loop_modes(spec, Kss, rate_hz, tuple(at), delay_samples)[:self.shaper_modes]:
                    if not any(abs(w - w0) <= 1e-3 * w0 and abs(z - z0) <= 1e-3 for w0, z0 in modes):
                        modes.append((w, z))
            reference = ShapedReference(reference, design_shaper(self.shaper, modes))
        ff = None
        if self.feedforward != "none":
            from flexsim.motion_kinds import FEEDFORWARDS

            ff = FEEDFORWARDS[self.feedforward].load()(spec, reference)
        return reference, ff
