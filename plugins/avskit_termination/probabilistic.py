"""``prob``: probabilistic detection PD (paper §3.3.2, Eqs. 1–2; DESIGN §4).

Per real step a vector D over the k candidate locations is built from the current
observation only:

* target detected: ``d_j ∝ N(x_j; μ, σ²I)`` for j in the FOV, μ the detection's map
  point, with a floor ``ε`` (also outside the FOV);
* not detected: ``d_j = 1 − F1`` in the FOV (floored at ``ε``) and ``d_j = 1`` outside.

  The paper (and DESIGN.md) put ``F1`` outside the FOV. Only the ratio of the two values
  matters once D is normalised, and ``(1 − F1) / F1`` exceeds 1 when F1 < 0.5: with a
  real detector (the shipped TDID's F1 is 0.31) each view *without* a detection made the
  locations in view more likely than the rest, until PD exited on them with nothing
  detected (POMP-PD SR 0.19 against POMP's 0.53 with ``tdid``; 68 % localisation
  errors). ``1 − F1`` against 1 is the likelihood of a miss (F1 standing for the
  recall) when the target is in view against when it is not: always ≤ 1, so a miss
  always moves belief out of the view, by as much as the detector deserves. With perfect
  detections (F1 = 1) both forms give the same D.

D is normalised and the history vector R is updated ``p_j ← p_j d_j / Σ p d`` (Eq. 1).
Exploration ends when a location j in the FOV has ``p_j ≥ τ = c / k`` (Eq. 2; the paper
writes c/n with n the number of locations). The authors' planner has no floor, so a
single zero is permanent and an all-zero product never recovers; ``ε`` prevents that.
``ε`` is also how much a single detection is trusted: the likelihood ratio between the
detection's neighbourhood and anywhere else is at most 1/ε. The defaults (σ = 0.3 m,
ε = 0.3) were chosen on the synthetic benchmark with the ``sim`` detector: ε = 0.05 lets
one false positive end the search (SR 0.68 for POMP-PD on syn_easy_1 + syn_medium_2),
ε = 0.3 needs about two consistent detections (SR 0.81), at a few extra moves with
perfect detections.
F1 is the detector's per-class F1 from a calibration file (``avskit detectors
calibrate``), else the detector's own ``default_f1``, else :data:`DEFAULT_F1`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avskit.calibration import DEFAULT_F1, load_f1_table
from avskit.interfaces import Exit, Observation, TerminationRule


class ProbTermination(TerminationRule):
    name = "prob"
    summary = "probabilistic detection: accumulate D into R, stop when p_j >= c/k in view (PD)"

    @dataclass(frozen=True)
    class Options:
        """``c``: threshold constant (authors: 10); ``sigma``: std of the detection Gaussian (m);
        ``epsilon``: floor of D; ``calibration``: calibration JSON with per-class F1;
        ``f1``: force one F1 for every class."""

        c: float = 10.0
        sigma: float = 0.3
        epsilon: float = 0.3
        calibration: str | None = None
        f1: float | None = None

    def reset(self, scene, target, detector):
        o = self.options
        self.locations = scene.locations
        self.k = scene.k
        self.R = np.full(self.k, 1.0 / self.k)
        self.tau = o.c / self.k
        if o.f1 is not None:
            self.f1, self.f1_source = float(o.f1), "option f1"
        elif o.calibration:
            table = load_f1_table(o.calibration)
            self.f1, self.f1_source = table.f1(target.instance_id), table.source
        elif detector.default_f1 is not None:
            self.f1, self.f1_source = float(detector.default_f1), f"detector {detector.name} default"
        else:
            self.f1, self.f1_source = DEFAULT_F1, "avskit default"
        self.D = np.full(self.k, 1.0 / self.k)

    def observation_vector(self, obs: Observation) -> np.ndarray:
        """D for one observation (normalised to sum 1)."""
        eps = self.options.epsilon
        fov = obs.fov
        if obs.detected:
            mu = np.asarray(obs.detections[0].point, dtype=float)
            d2 = np.sum((self.locations - mu) ** 2, axis=1)
            g = np.exp(-0.5 * d2 / self.options.sigma ** 2)
            d = np.where(fov, np.maximum(g, eps), eps)
        else:
            d = np.where(fov, max(1.0 - self.f1, eps), 1.0)
        return d / d.sum()

    def update(self, obs):
        self.D = self.observation_vector(obs)
        post = self.R * self.D
        total = post.sum()
        self.R = post / total if total > 0 else np.full(self.k, 1.0 / self.k)
        inview = np.flatnonzero(obs.fov & (self.R >= self.tau))
        if inview.size == 0:
            return None
        j = int(inview[np.argmax(self.R[inview])])
        return Exit(j, (float(self.locations[j, 0]), float(self.locations[j, 1])), "probability")

    def state(self):
        return {"R": self.R, "D": self.D, "tau": self.tau}

    def describe(self):
        d = super().describe()
        f1 = getattr(self, "f1", None)
        if f1 is not None:
            d["f1"], d["f1_source"] = f1, self.f1_source
        return d
