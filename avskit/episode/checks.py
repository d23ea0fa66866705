"""The plugin boundary: every value a component returns is checked where the runner
receives it (a legal action index, non-empty in-range integer particles, well-formed
detections, an Exit at a known location, a docking outcome, a posterior), and an
exception raised by a component is wrapped. Both become a
:class:`~avskit.errors.ComponentError` naming the component, its kind, its distribution
and what it returned. (:class:`~avskit.errors.AvskitError` raised by a component, e.g. a
missing file, stays a user error.)
"""
from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from avskit.errors import AvskitError, ComponentError
from avskit.interfaces import Detection, Exit
from avskit.scene import Scene

#: what ``DockingStrategy.dock`` may return
DOCKING_OUTCOMES = ("reached", "no_path", "step_limit")


def component_error(kind: str, comp: Any, problem: str) -> ComponentError:
    """A :class:`ComponentError` for ``comp``, naming the distribution that registered it."""
    entry = None
    if comp is not None:
        from avskit.registry import get_registry

        entry = get_registry().entry_of(comp)
    if entry is not None:
        dist = f"{entry.distribution} {entry.version}".strip()
    elif comp is None:
        dist = "?"
    else:
        dist = f"unregistered class {type(comp).__module__}.{type(comp).__qualname__}"
    name = getattr(comp, "name", "") or type(comp).__name__
    return ComponentError(kind, name, dist, problem)


def termination_posterior(termination) -> np.ndarray | None:
    """The termination's posterior over the locations (None if it keeps none, or if there is
    no termination), checked."""
    if termination is None:
        return None
    post = call("termination", termination, "posterior")
    if post is None:
        return None
    post = np.asarray(post, dtype=float)
    if post.ndim != 1 or not np.all(np.isfinite(post)) or (post < 0).any() or not post.sum() > 0:
        raise component_error("termination", termination, f"returned {show_value(post)} from posterior(); expected "
                              "None or a non-negative (k,) array with a positive sum")
    return post


def call(kind: str, comp: Any, method: str, *args):
    """``comp.method(*args)``; an exception other than a user error becomes a ComponentError."""
    try:
        return getattr(comp, method)(*args)
    except (AvskitError, ComponentError):
        raise
    except Exception as exc:
        raise component_error(kind, comp, f"raised {type(exc).__name__} in {method}(): {exc}") from exc


def show_value(value: Any, limit: int = 80) -> str:
    """A short repr of a returned value, with its type."""
    text = repr(value)
    if len(text) > limit:
        text = text[:limit - 3] + "..."
    return f"{text} ({type(value).__name__})"


def check_action(kind: str, comp: Any, action: Any, scene: Scene, pose: int) -> int:
    """``action`` as an int if it is a legal action index at ``pose``, else a ComponentError."""
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (numbers.Integral, np.integer)):
        raise component_error(kind, comp, f"returned action {show_value(action)} at pose {pose}; an action "
                              "is an int index of a column of scene.next_pose")
    a = int(action)
    n_actions = scene.next_pose.shape[1]
    names = list(getattr(scene, "actions", ())) or [str(i) for i in range(n_actions)]
    legal = [f"{i} ({names[i] if i < len(names) else i})" for i in range(n_actions)
             if scene.next_pose[pose, i] >= 0]
    if not 0 <= a < n_actions:
        raise component_error(kind, comp, f"returned action {a} at pose {pose}, not an action index "
                              f"0..{n_actions - 1}; legal there: {', '.join(legal) or 'none'}")
    if scene.next_pose[pose, a] < 0:
        name = names[a] if a < len(names) else str(a)
        raise component_error(kind, comp, f"returned action {a} ({name}) at pose {pose}, an impossible "
                              f"move there; legal there: {', '.join(legal) or 'none'}")
    return a


def checked_move(env: Any, action: Any, known: Scene, world: Scene) -> int:
    """One real move of ``env`` (an episode's world: ``pose``, ``moves_left``, ``actions``,
    ``poses``, ``visited``, ``mover``): the mover's action checked against the moves of
    ``known`` (the scene it plans on), the new pose from ``world`` (where it really moves);
    no move left, or an action that is not legal there, is the mover's ComponentError."""
    kind, comp = env.mover
    if env.moves_left <= 0:
        raise component_error(kind, comp, f"asked for a move ({action!r}) with no moves left")
    a = check_action(kind, comp, action, known, env.pose)
    nxt = int(world.next_pose[env.pose, a])
    env.pose = nxt
    env.moves_left -= 1
    env.actions.append(a)
    env.poses.append(nxt)
    env.visited[nxt] = True
    return nxt


def check_particles(comp: Any, particles: Any, scene: Scene, method: str, kind: str = "belief",
                    allow_empty: bool = False) -> np.ndarray:
    """A 1-D integer array of location indices in 0..k−1 (non-empty unless allowed)."""
    where = f"from {method}()"
    if not isinstance(particles, np.ndarray):
        raise component_error(kind, comp, f"returned {show_value(particles)} {where}; particles are a "
                              "numpy array of location indices")
    if particles.ndim != 1:
        raise component_error(kind, comp, f"returned particles of shape {particles.shape} {where}; "
                              "expected a 1-D array")
    if particles.size == 0 and not allow_empty:
        raise component_error(kind, comp, f"returned an empty particle array {where}")
    if particles.size and not np.issubdtype(particles.dtype, np.integer):
        raise component_error(kind, comp, f"returned particles of dtype {particles.dtype} {where}; "
                              "location indices are integers")
    if particles.size:
        lo, hi = int(particles.min()), int(particles.max())
        if lo < 0 or hi >= scene.k:
            bad = lo if lo < 0 else hi
            raise component_error(kind, comp, f"returned particle {bad} {where}, outside the scene's "
                                  f"locations 0..{scene.k - 1}")
    return particles


def finite_numbers(values: Any, n: int) -> bool:
    try:
        return (len(values) == n and all(isinstance(v, (numbers.Real, np.floating, np.integer))
                                         and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)
                                         for v in values))
    except TypeError:
        return False


def check_detections(comp: Any, raw: Any, scene: Scene) -> list[Detection]:
    """``Detector.detect``'s result: a list of Detection with well-formed boxes and scores."""
    if raw is None or isinstance(raw, (str, bytes, Detection)) or not hasattr(raw, "__iter__"):
        raise component_error("detector", comp, f"returned {show_value(raw)} from detect(); expected a list "
                              "of avskit.interfaces.Detection")
    out = list(raw)
    for d in out:
        if not isinstance(d, Detection):
            raise component_error("detector", comp, f"returned {show_value(d)} in its detections; expected "
                                  "avskit.interfaces.Detection")
        if not finite_numbers(d.box, 4) or d.box[2] < d.box[0] or d.box[3] < d.box[1]:
            raise component_error("detector", comp, f"returned a malformed box {d.box!r}; expected four "
                                  "finite numbers (xmin, ymin, xmax, ymax) with xmin ≤ xmax, ymin ≤ ymax")
        if not finite_numbers((d.score,), 1):
            raise component_error("detector", comp, f"returned score {show_value(d.score)}; expected a finite number")
        if d.point is not None and not finite_numbers(d.point, 2):
            raise component_error("detector", comp, f"returned map point {d.point!r}; expected None or (x, y)")
        if (isinstance(d.location, (bool, np.bool_)) or not isinstance(d.location, (numbers.Integral, np.integer))
                or not -1 <= int(d.location) < scene.k):
            raise component_error("detector", comp, f"returned location {show_value(d.location)}; expected −1 or "
                                  f"a location index 0..{scene.k - 1}")
    return out


def check_exit(comp: Any, exit_: Any, scene: Scene) -> Exit | None:
    """``TerminationRule.update``'s result: None or an Exit at a location of the scene."""
    if exit_ is None:
        return None
    if not isinstance(exit_, Exit):
        raise component_error("termination", comp, f"returned {show_value(exit_)} from update(); expected "
                              "None or avskit.interfaces.Exit")
    loc = exit_.location
    if (isinstance(loc, (bool, np.bool_)) or not isinstance(loc, (numbers.Integral, np.integer))
            or not 0 <= int(loc) < scene.k):
        raise component_error("termination", comp, f"returned an Exit at location {show_value(loc)}; expected a "
                              f"location index 0..{scene.k - 1}")
    conf = exit_.confidence
    if conf is not None and (isinstance(conf, (bool, np.bool_)) or not isinstance(conf, (numbers.Real, np.floating))
                             or not 0.0 <= float(conf) <= 1.0):
        raise component_error("termination", comp, f"returned an Exit with confidence {show_value(conf)}; "
                              "expected None or a probability in [0, 1]")
    return exit_


def exit_confidence(exit_: Exit | None) -> float | None:
    """The record's ``exit_confidence``: the exit's ``confidence`` as a float rounded to 6
    places (None without an exit or a confidence)."""
    conf = None if exit_ is None else exit_.confidence
    return None if conf is None else round(float(conf), 6)
