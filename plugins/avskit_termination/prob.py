"""``prob``: probabilistic detection PD (paper §3.3.2, Eqs. 1–2; docs/method.md §1).

PD keeps a distribution R over the k candidate locations, multiplies it at every real
step by a likelihood vector D of the current observation only, and ends exploration
when a location in view is probable enough (Eq. 1: ``p_j ← p_j d_j / Σ p d``).

The likelihood model (``model``)
--------------------------------
``derived`` (default) comes from what a calibration measures for the target's class
(:func:`avskit.detection.calibrate.search_stats`, written by ``avskit detectors calibrate``):

* ``r`` — recall: P(o = 1 with a true box | target in view). r depends on the distance
  from the pose to the location (``recall_by_distance``, the pooled profile combined with
  the class's recall in log-odds: :meth:`~avskit.detection.model.DetectionModel.recall_at`;
  never 0 or 1, so a miss never rules a place out), so ``r_j`` below;
* ``f`` — false-positive rate: P(o = 1 | target not in view), per frame;
* ``w`` — wrong detections with the target in view: P(o = 1 with a false box | target in
  view), per frame (``fp_rate_in_view``; ``in_view=product`` or a calibration without it:
  w is taken as (1 − r) f);
* ``σ`` — spread (m) of a true positive's map point around the target.

Per class (``classes``): the pooled r, f, w for every class (``pooled``, the default),
the class's own where it has enough frames (``class``), or the class's shrunk toward the
pooled ones by ``shrink_frames`` (``shrunk``; :func:`avskit.detection.model.class_model`).
The defaults (pooled, ``repeats=independent``, ``scores=False``) are the paper's plain
reading; each addition is an option whose factorial is in docs/reproduction.md.

Let F be the candidate locations in view (row ``L[pose]``), |F| their number, and let a
false positive land uniformly on F. For the hypothesis "target at j":

* **no detection**: P(o = 0 | j ∈ F) = 1 − r_j − w (floored at 1e-6) and P(o = 0 | j ∉ F)
  = 1 − f, so after normalising ``d_j = (1 − r_j − w)/(1 − f)`` in view and ``1``
  elsewhere (``product``: exactly 1 − r_j in view);
* **detection at location m**: the best detection is the target's or a wrong one
  (disjoint): P(m | j ∈ F) = r_j K(m, j) + w/|F| (``product``: + (1 − r_j) f/|F|) and
  P(m | j ∉ F) = f/|F|, with K(m, ·) the Gaussian kernel exp(−|x_m − x_j|²/2σ²)
  normalised over F (the probability that a true detection of a target at j lands on
  m). The "floor" of D is the false-positive term: it follows from the calibration, and
  is 0 for a detector without false positives (``gt``: f = w = 0), for which one
  detection settles the location.

Repeated false positives (``repeats``). A learned detector's false positives are not
independent across views: TDID fires again and again on the same look-alike object. The
calibration measures ρ = P(a false positive lands again *anywhere* within REPEAT_RADIUS
(0.5 m) of m | one fired at m and m is in view) (``fp_repeat.repeat``): a probability per
neighbourhood, not per location. ``repeats="sticky"`` uses it: at a location m near one
where a detection landed before, a new detection's false-positive likelihood (per landing
location, like r K) is ρ spread over the n(m) places within REPEAT_RADIUS of m in view,
ρ / n(m), and never below f/|F| (w/|F| in view): the look-alike is expected to fire
again. ``repeats="sticky-both"`` carries the same assumption over to misses: if the
target is elsewhere, a look-alike that fired before stays silent in a view with
probability 1 − ρ (a per-neighbourhood event: ρ unspread), so a miss near a place that
fired is evidence (1 − r)/(1 − ρ) against it rather than 1 − r.
``repeats="independent"`` (default) is the plain product of per-view likelihoods.

``repeats="lookalike"`` (avskit's extension, docs/method.md §2) models a look-alike
instead of discounting it: every place m is either a look-alike (it fires, i.e. a
detection lands within 0.5 m of it, with probability q = ρ whenever in view), or
background (fires with b), with prior P(look-alike) = π; the target's place fires with
r(d). Views are independent given the types, so the posterior is exact and O(k) per
step: P(j | h) ∝ T_j / A_j, T_j = Π r^F (1 − r)^N over the views of j and
A_j = π Π q^F (1 − q)^N + (1 − π) Π b^F (1 − b)^N (F / N: the views of j that fired /
did not); a view that fired also weighs each j by where in the neighbourhood the detection
landed, max(exp(−|x_m − x_j|²/2σ²), 0.05), so that the exit names the place the
detections land on rather than any neighbour within 0.5 m. The per-place fire rate u = f · n̄ / |F̄| away from the target (f the
false-positive rate per frame, n̄ the mean number of places within 0.5 m, |F̄| the mean
number of places in view) fixes π q + (1 − π) b = u, with b = ``background`` × u. What was measured and chosen is in ``docs/reproduction.md``.

Scores (``scores=True``; off by default). A detection's score carries evidence: the calibration keeps a
histogram of the scores of true and false positive observations, and the true-detection
term is multiplied by λ(s) = P(s | true) / P(s | false) (add-one smoothed bins above the
0.9 cut): P(m, s | j ∈ F) ∝ r_j λ(s) K(m, j) + (1 − r_j) f/|F|. With the shipped TDID a
detection scoring ≥ 0.995 is about 3.6 times the evidence of one scoring 0.90–0.95.

The exit rule. With a calibrated D, R is a real posterior, and the paper's threshold
τ = c/k (c = 10: ten times the uniform prior) is reached by one detection of almost any
detector, which is POMP's first-detection exit again. ``derived`` therefore exits when a
location in view has posterior mass ≥ ``confidence`` within ``merge_radius`` of it (the
Gaussian spreads one object's mass over neighbouring cells). ``confidence`` was chosen
on non-benchmark scenes (docs/reproduction.md). ``exit="tau"`` keeps the paper's c/k.

Deadline (``deadline``, moves). When a detector cannot tell its look-alike from the
target, the posterior may never reach ``confidence``; after ``deadline`` real moves PD
exits at the most probable location, in view or not, leaving the rest of the budget for
docking (exit reason ``deadline``; 150, checked against 120, 170 and 185 moves in
docs/reproduction.md). Every exit carries its ``confidence`` (:class:`avskit.interfaces.Exit`):
the mass within ``merge_radius`` of the location (``exit=tau``, paper, floor: R there).

Revisits (``revisits``). Every detector here gives one frame the same detections each
time, so a view from a pose already observed is no new evidence. ``count`` (default, the
paper's per-step product) multiplies it in anyway; ``skip`` counts each pose once (the
look-alike model's evidence too); the deadline still counts every move.

``paper`` is the paper's literal rule as printed: detected → ``d_j = 0`` outside the FOV
and N(x_j; μ, σ²I) inside; not detected → ``d_j = F1`` inside the FOV and ``1 − F1``
outside (so for F1 > 0.5 a miss makes the view *more* likely, and with F1 = 1 it rules
out everything outside the view; docs/method.md §1); exit at τ = c/k. ``floor`` is a floored
rule: ``d_j = max(N, ε)`` (floor ε also outside) when detected, ``max(1 − F1, ε)`` in
view and 1 outside when not; exit at τ = c/k. Both read F1 from the calibration (or the
detector's ``default_f1``). An all-zero product (possible with ``paper``, or with a
detector without false positives) restarts R from the current D.

Calibration: ``calibration=FILE``, else the file the detector ships for its current
options (``Detector.default_calibration``), else :data:`GENERIC_MODEL` (recorded in the
results as the source).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from avskit.detection.model import (CLASS_CHOICES, GENERIC_MODEL, REPEAT_RADIUS, DetectionModel, DetectorBelief,
                                    LookalikeModel, class_model, detector_calibration_path,
                                    location_sq_dists)
from avskit.formats.calibration import DEFAULT_F1, load_calibration
from avskit.errors import OptionError
from avskit.interfaces import Exit, Observation, TerminationRule

MODELS = ("derived", "paper", "floor")
REPEATS = ("sticky", "sticky-both", "independent", "lookalike")
IN_VIEW = ("measured", "product")
#: ``repeats=lookalike``: the floor of the landing kernel (a detection of the target lands on
#: a neighbour at least this fraction as often as on its own place)
KERNEL_FLOOR = 0.05


class ProbTermination(TerminationRule):
    name = "prob"
    summary = "probabilistic detection: Bayes over locations from a calibrated detector model (PD)"

    @dataclass(frozen=True)
    class Options:
        """Options of ``prob`` (module docstring)."""

        model: str = field(default="derived", metadata={"help": "likelihood model: derived (from calibration), paper (literal F1 rule), floor (floored F1 rule)"})
        calibration: str | None = field(default=None, metadata={"help": "calibration JSON (``avskit detectors calibrate``); default: the detector's own"})
        confidence: float = field(default=0.999, metadata={"min": 0, "min_open": True, "max": 1, "help": "derived: posterior mass near a location in view that ends exploration"})
        merge_radius: float = field(default=0.5, metadata={"min": 0, "help": "derived: radius (m) within which posterior mass counts for one location"})
        repeats: str = field(default="independent", metadata={"help": "derived: repeated false positives: independent (the plain product of views; the default), sticky (a repeat detection's FP likelihood is the measured ρ spread over the places within 0.5 m in view), sticky-both (also a miss near a place that fired: (1 − r)/(1 − ρ)) or lookalike"})
        background: float = field(default=0.1, metadata={"min": 0, "max": 1, "help": "repeats=lookalike: a background place's fire rate b as a fraction of the mean per-place rate u"})
        scores: bool = field(default=False, metadata={"help": "derived: weigh a detection by its calibrated score likelihood ratio"})
        exit: str = field(default="", metadata={"help": "exit rule: posterior (``confidence``; derived's default) or tau (paper's c/k)"})
        revisits: str = field(default="count", metadata={"help": "a view from a pose already observed in this episode: count (the paper's per-step product) or skip (no new evidence: a detector gives the same frame the same detections)"})
        deadline: int = field(default=150, metadata={"min": 0, "help": "after this many real moves without an exit, exit at the most probable location (so that the move limit is not spent searching; 0 = never)"})
        c: float = field(default=10.0, metadata={"min": 0, "help": "paper/floor (and exit=tau): threshold constant c of τ = c/k (authors: 10)"})
        sigma: float | None = field(default=None, metadata={"min": 0, "help": "std (m) of the detection Gaussian; derived: default from the calibration"})
        epsilon: float = field(default=0.3, metadata={"min": 0, "max": 1, "help": "floor model only: floor ε of D"})
        recall: float | None = field(default=None, metadata={"min": 0, "max": 1, "help": "override the calibrated recall r for every class"})
        fp_rate: float | None = field(default=None, metadata={"min": 0, "max": 1, "help": "override the calibrated false-positive rate f per frame for every class"})
        f1: float | None = field(default=None, metadata={"min": 0, "max": 1, "help": "paper/floor: force one F1 for every class"})
        classes: str = field(default="pooled", metadata={"help": "derived: per-class r and f: pooled (every class the pooled values), class (the class's own with enough frames) or shrunk (toward pooled by shrink_frames)"})
        shrink_frames: float = field(default=50.0, metadata={"min": 0, "help": "classes=shrunk: n0 of (n x_class + n0 x_pooled) / (n + n0)"})
        in_view: str = field(default="measured", metadata={"help": "derived: wrong detections with the target in view: measured (the calibration's fp_rate_in_view w) or product ((1 − r) f)"})

        def __post_init__(self) -> None:
            if self.model not in MODELS:
                raise OptionError(f"prob: model must be one of {', '.join(MODELS)}, got {self.model!r}")
            if self.repeats not in REPEATS:
                raise OptionError(f"prob: repeats must be one of {', '.join(REPEATS)}, got {self.repeats!r}")
            if self.revisits not in ("skip", "count"):
                raise OptionError(f"prob: revisits must be skip or count, got {self.revisits!r}")
            for name, choices in (("classes", CLASS_CHOICES), ("in_view", IN_VIEW)):
                if getattr(self, name) not in choices:
                    raise OptionError(f"prob: {name} must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
            if self.exit not in ("", "posterior", "tau"):
                raise OptionError(f"prob: exit must be posterior or tau, got {self.exit!r}")
            if self.exit == "posterior" and self.model != "derived":
                raise OptionError("prob: exit=posterior needs model=derived (the other models' R is not a posterior)")
            if not 0.0 < self.confidence <= 1.0:
                raise OptionError(f"prob: confidence must be in (0, 1], got {self.confidence}")
            for name in ("recall", "fp_rate", "f1"):
                v = getattr(self, name)
                if v is not None and not 0.0 <= v <= 1.0:
                    raise OptionError(f"prob: {name} must be in [0, 1], got {v}")
            if self.sigma is not None and not self.sigma > 0:
                raise OptionError(f"prob: sigma must be > 0, got {self.sigma}")
            if self.merge_radius < 0:
                raise OptionError(f"prob: merge_radius must be ≥ 0, got {self.merge_radius}")
            if self.deadline < 0:
                raise OptionError(f"prob: deadline must be ≥ 0 moves, got {self.deadline}")

    # -- set-up ------------------------------------------------------------------------
    def reset(self, scene, target, detector):
        o = self.options
        self.locations = scene.locations
        self.poses = scene.poses
        self.k = scene.k
        self.R = np.full(self.k, 1.0 / self.k)
        self.D = np.full(self.k, 1.0 / self.k)
        self.tau = o.c / self.k
        self.moves = -1  # update() is called once at the start pose, then once per real move
        self.exit_rule = o.exit or ("posterior" if o.model == "derived" else "tau")
        self.skip_revisits = o.revisits == "skip"
        self.observed = set()  # poses whose view has been counted
        self._recall: dict = {}
        path = o.calibration or detector_calibration_path(detector)
        calib = load_calibration(path) if path else None
        if o.model == "derived":
            self.dm = self._derived_model(calib, target, detector)
            self.sigma = o.sigma if o.sigma is not None else self.dm.sigma
            # w: wrong detections per frame with the target in view (None: the product (1 − r) f)
            self.w = self.dm.fp_rate_in_view if o.in_view == "measured" else None
            # locations within REPEAT_RADIUS of one where a detection landed (kept up to date
            # in update(): a repeat there is expected from a look-alike)
            self.near_fired = np.zeros(self.k, dtype=bool)
            self._d2 = location_sq_dists(self.locations)
            # 1.0 where two locations are within merge_radius: R's mass near each j is near @ R
            self.near = (self._d2 <= o.merge_radius ** 2).astype(float)
            self._most_near = int(self.near.sum(axis=1).max())  # the largest neighbourhood
            self.repeat_near = self._d2 <= REPEAT_RADIUS ** 2
            self._reset_lookalike(scene)
        else:
            self.sigma = o.sigma if o.sigma is not None else 0.3
            self._d2 = None
            if o.f1 is not None:
                self.f1, self.f1_source = float(o.f1), "option f1"
            elif calib is not None:
                self.f1, self.f1_source = calib.f1_table.f1(target.instance_id), calib.path
            elif detector.default_f1 is not None:
                self.f1, self.f1_source = float(detector.default_f1), f"detector {detector.name} default"
            else:
                self.f1, self.f1_source = DEFAULT_F1, "avskit default"

    def _reset_lookalike(self, scene) -> None:
        """The look-alike model's q, b, π and its per-place log evidence (kept with every
        ``repeats``: ``lookalike`` reads it for R, a detector-aware planner at every decision)."""
        self.lookalike = LookalikeModel.for_scene(self.dm, scene.L, self.repeat_near.sum(axis=1),
                                                  self.options.background)
        self.q, self.b, self.pi = self.lookalike.q, self.lookalike.b, self.lookalike.pi
        self.log_t = np.zeros(self.k)  # Σ over views of j: log r or log(1 − r)
        self.log_la = np.zeros(self.k)  # Σ log q or log(1 − q)
        self.log_bg = np.zeros(self.k)  # Σ log b or log(1 − b)

    def _accumulate(self, obs) -> None:
        """Add one view to the look-alike model's per-place evidence (class docstring)."""
        fov = obs.fov
        fired = np.zeros(self.k, dtype=bool)
        if obs.detected:
            fired = self.repeat_near[int(obs.detections[0].location)] & fov
        r = np.clip(self.recall_in_view(obs), 1e-6, 1 - 1e-6)
        miss = fov & ~fired
        self.log_t[fired] += np.log(r[fired])
        if obs.detected:  # where in the fired neighbourhood the target's detection landed
            self.log_t[fired] += self._landing_log_kernel(int(obs.detections[0].location))[fired]
        self.log_t[miss] += np.log1p(-r[miss])
        self.log_la[fired] += np.log(self.q)
        self.log_la[miss] += np.log1p(-self.q)
        self.log_bg[fired] += np.log(self.b)
        self.log_bg[miss] += np.log1p(-self.b)

    def _landing_log_kernel(self, m: int) -> np.ndarray:
        """log max(exp(−|x_m − x_j|² / 2σ²), KERNEL_FLOOR) for every j: how much less likely a
        detection of a target at j lands on m than one at m itself (the Gaussian of the
        calibrated σ, floored so that one detection on a neighbour cannot rule j out)."""
        sigma = max(float(self.sigma), 1e-6)
        return np.maximum(-0.5 * self._d2[m] / sigma ** 2, np.log(KERNEL_FLOOR))

    def _update_lookalike(self) -> None:
        """The exact posterior of the look-alike model after the views so far."""
        log_a = np.logaddexp(np.log(self.pi) + self.log_la, np.log1p(-self.pi) + self.log_bg)
        log_r = self.log_t - log_a
        post = np.exp(log_r - log_r.max())
        post /= post.sum()
        self.D = post / np.maximum(self.R, 1e-300)
        self.D /= self.D.sum()
        self.R = post

    def lookalike_probability(self) -> np.ndarray:
        """P(place m is a look-alike | h) for every m (``repeats=lookalike``)."""
        la = np.log(self.pi) + self.log_la
        return np.exp(la - np.logaddexp(la, np.log1p(-self.pi) + self.log_bg))

    def _derived_model(self, calib, target, detector) -> DetectionModel:
        o = self.options
        if calib is not None:
            dm = class_model(calib, target.instance_id, classes=o.classes, shrink_frames=o.shrink_frames)
        else:
            dm = GENERIC_MODEL
        if o.recall is not None or o.fp_rate is not None:
            dm = DetectionModel(recall=dm.recall if o.recall is None else o.recall,
                                fp_rate=dm.fp_rate if o.fp_rate is None else o.fp_rate, sigma=dm.sigma,
                                source=dm.source + " + options", recall_by_distance=() if o.recall is not None
                                else dm.recall_by_distance, repeat=dm.repeat, pooled_recall=dm.pooled_recall,
                                fp_rate_in_view=dm.fp_rate_in_view)
        return dm

    # -- the likelihood ----------------------------------------------------------------
    def observation_vector(self, obs: Observation) -> np.ndarray:
        """D for one observation (normalised to sum 1; a zero vector is returned as is)."""
        if self.options.model == "derived":
            d = self._derived_likelihood(obs)
        elif self.options.model == "paper":
            d = self._paper_likelihood(obs)
        else:
            d = self._floor_likelihood(obs)
        total = d.sum()
        return d / total if total > 0 else d

    def recall_in_view(self, obs: Observation) -> np.ndarray:
        """r_j for every location (distance from the current pose to j; read-only, kept per pose)."""
        if (r := self._recall.get(obs.pose)) is None:
            r = self._recall[obs.pose] = self.dm.recall_at(np.hypot(*(self.locations - self.poses[obs.pose, :2]).T))
            r.setflags(write=False)
        return r

    def _kernel(self, m: int, fov: np.ndarray) -> np.ndarray:
        """K(m, j) for every j: P(a true detection of a target at j lands on m), 0 off F."""
        sigma = max(float(self.sigma), 1e-6)
        fov_idx = np.flatnonzero(fov)
        g = np.exp(-0.5 * self._d2[np.ix_(fov_idx, fov_idx)] / sigma ** 2)  # g[m', j]
        z = g.sum(axis=0)  # Σ over landing places m' in F, for each j in F
        col = np.flatnonzero(fov_idx == m)
        out = np.zeros(self.k)
        if col.size:
            out[fov_idx] = g[col[0]] / z
        return out

    def _derived_likelihood(self, obs: Observation) -> np.ndarray:
        fov, w = obs.fov, self.w
        r = self.recall_in_view(obs)
        if not obs.detected:
            if w is None:
                d = np.where(fov, 1.0 - r, 1.0)
            else:  # P(o = 0 | j ∈ F) = 1 − r_j − w against P(o = 0 | j ∉ F) = 1 − f
                d = np.where(fov, np.maximum(1.0 - r - w, 1e-6) / max(1.0 - self.dm.fp_rate, 1e-6), 1.0)
            if self.options.repeats == "sticky-both" and self.dm.repeat is not None:
                # a look-alike that fired before fires again with ρ, so under "the target is
                # elsewhere" a miss there has probability 1 − ρ: in view and near a fired
                # place, a miss is evidence (1 − r)/(1 − ρ), not 1 − r
                d[fov & self.near_fired] /= max(1.0 - float(self.dm.repeat), 1e-9)
            return d
        m = int(obs.detections[0].location)
        n_fov = max(int(fov.sum()), 1)
        fp = self.dm.fp_rate / n_fov
        fp_in = (1.0 - r) * fp if w is None else w / n_fov  # the wrong-detection term for j in F
        if self.options.repeats != "independent" and self.dm.repeat is not None and self.near_fired[m]:
            # ρ is per neighbourhood: spread over the places within REPEAT_RADIUS of m in view
            rho = float(self.dm.repeat) / max(int(np.count_nonzero(self.repeat_near[m] & fov)), 1)
            fp, fp_in = max(fp, rho), np.maximum(fp_in, (1.0 - r) * rho if w is None else rho)
        # the score's likelihood ratio P(s | true) / P(s | false) scales the true-detection term
        lam = self.dm.score_ratio(float(obs.detections[0].score)) if self.options.scores else 1.0
        return np.where(fov, lam * r * self._kernel(m, fov) + fp_in, fp)

    def _paper_likelihood(self, obs: Observation) -> np.ndarray:
        fov = obs.fov
        if obs.detected:
            mu = np.asarray(obs.detections[0].point, dtype=float)
            g = np.exp(-0.5 * np.sum((self.locations - mu) ** 2, axis=1) / self.sigma ** 2)
            return np.where(fov, g, 0.0)
        return np.where(fov, self.f1, 1.0 - self.f1)

    def _floor_likelihood(self, obs: Observation) -> np.ndarray:
        eps = self.options.epsilon
        fov = obs.fov
        if obs.detected:
            mu = np.asarray(obs.detections[0].point, dtype=float)
            g = np.exp(-0.5 * np.sum((self.locations - mu) ** 2, axis=1) / self.sigma ** 2)
            return np.where(fov, np.maximum(g, eps), eps)
        return np.where(fov, max(1.0 - self.f1, eps), 1.0)

    # -- the step ----------------------------------------------------------------------
    def update(self, obs):
        if self.skip_revisits:
            if obs.pose in self.observed:  # the same frame again: nothing new to count
                self.D = np.full(self.k, 1.0 / self.k)
                return self._exit(obs)
            self.observed.add(obs.pose)
        if self.options.model == "derived":
            self._accumulate(obs)
        if self.options.model == "derived" and self.options.repeats == "lookalike":
            self._update_lookalike()
            self.near_fired |= self.repeat_near[int(obs.detections[0].location)] if obs.detected else False
            return self._exit(obs)
        self.D = self.observation_vector(obs)
        post = self.R * self.D
        total = post.sum()
        if total > 0:
            self.R = post / total
        elif self.D.sum() > 0:  # every hypothesis ruled out: start again from this view
            self.R = self.D / self.D.sum()
        else:
            self.R = np.full(self.k, 1.0 / self.k)
        if self.options.model == "derived" and obs.detected:
            self.near_fired |= self.repeat_near[int(obs.detections[0].location)]
        return self._exit(obs)

    def _exit(self, obs) -> Exit | None:
        """The exit, if any, with its ``confidence``: the mass within merge_radius of the
        location (``exit=tau`` and paper/floor: R there), also at the deadline."""
        self.moves += 1
        dl = self.options.deadline
        tau = self.exit_rule == "tau"
        if dl and self.moves >= dl:  # out of time: the most probable location, in view or not
            j = int(np.argmax(self.R))
            return self._exit_at(j, "deadline", self.R[j] if tau else self.near[j] @ self.R)
        if tau:
            score, thr = self.R, self.tau
        else:
            thr = self.options.confidence
            if not self._may_reach(thr):
                return None
            score = self.near @ self.R  # mass within merge_radius of each j
        inview = np.flatnonzero(obs.fov & (score >= thr))
        if inview.size == 0:
            return None
        j = int(inview[np.argmax(self.R[inview])])
        return self._exit_at(j, "probability", score[j])

    def _exit_at(self, j: int, reason: str, mass) -> Exit:
        return Exit(j, (float(self.locations[j, 0]), float(self.locations[j, 1])), reason, min(float(mass), 1.0))

    def _may_reach(self, thr: float) -> bool:
        """False when no location's mass within merge_radius can reach ``thr``: a
        neighbourhood holds at most the ``_most_near`` largest entries of R. A cheap test
        (no k × k product) with a margin far above rounding, so the exit is unchanged."""
        m = self._most_near
        top = self.R if m >= self.k else np.partition(self.R, self.k - m)[self.k - m:]
        return float(top.sum()) >= thr - 1e-9

    def posterior(self):
        """R with the ``derived`` model (a calibrated posterior); None with paper/floor."""
        return self.R if self.options.model == "derived" else None

    def planning_state(self) -> DetectorBelief | None:
        """What a detector-aware planner plans with (``derived`` only; docs/method.md §2):
        the exit threshold is ``confidence`` (``exit=tau``: None, the first detection)."""
        if self.options.model != "derived":
            return None
        conf = self.options.confidence if self.exit_rule == "posterior" else None
        dl = self.options.deadline
        return DetectorBelief(model=self.dm, lookalike=self.lookalike, posterior=self.R, log_la=self.log_la,
                              log_bg=self.log_bg, fired=np.flatnonzero(self.near_fired), confidence=conf,
                              deadline_steps=max(1, dl - self.moves) if dl else None,
                              skip_revisits=self.skip_revisits)

    def state(self):
        return {"R": self.R, "D": self.D, "tau": self.tau if self.exit_rule == "tau" else self.options.confidence}

    def describe(self):
        d = super().describe()
        if getattr(self, "dm", None) is not None and self.options.model == "derived":
            d["detection_model"] = {"recall": self.dm.recall, "fp_rate": self.dm.fp_rate, "sigma": self.sigma,
                                    "repeat": self.dm.repeat, "fp_rate_in_view": self.w, "source": self.dm.source}
            if self.options.repeats == "lookalike" and getattr(self, "pi", None) is not None:
                d["detection_model"].update(lookalike_rate=self.q, background_rate=self.b, lookalike_prior=self.pi)
        elif getattr(self, "f1", None) is not None:
            d["f1"], d["f1_source"] = self.f1, self.f1_source
        return d

