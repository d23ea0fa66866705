"""POMCP simulations that sample the detector's calibrated observations (docs/design.md §7).

``pomcp`` with ``observation="calibrated"`` runs :func:`simulate_detector` instead of
:func:`.kernel.simulate`. The tree, the UCB1 descent, the rollouts and the back-up are the
same; what changes is the simulated observation and what ends a simulation.

**Observations.** The state of a simulation is (pose, target location j, the places that
fired in it). At every simulated step at pose p:

* the target fires (a detection lands on j) with the calibrated recall at that distance,
  ``r_tab[j, p]``, if j is in view;
* a place that fired before — at the root (``hot_loc``: where real detections landed) or
  earlier in this simulation — fires again with q if it is a look-alike and b if it is
  background; its type is drawn once per simulation, at the root from PD's posterior
  P(look-alike | h) (``hot_pla``), for a place that first fires in the simulation from the
  same posterior conditioned on that fire;
* any other place in view fires at the per-frame false-positive rate f, landing uniformly
  on the locations in view (``fov_ptr``/``fov_idx``).

o = 1 iff anything fired. Both o = 0 and o = 1 are branches of the tree: the child of
(node, a, o) is ``ch_child[node, a + o·A]``.

**Exits.** The simulation ends where PD would end the real search: when a place that
fired has posterior mass ≥ the confidence under the same look-alike model PD keeps (an
exact per-place posterior, docs/design.md §7). A place's log-odds are its root log-odds
(``prior_lodds``: PD's posterior) plus what the simulated views added: for a view that
fired, log r at the target hypothesis against log(π q + (1 − π) b) under "not the target",
for a view that did not, the complements, with the type probabilities updated exactly
(``la0``/``bg0`` hold the root's accumulated log evidence under the two types). The other
places' mass is held at its root value (a view that misses elsewhere would only raise the
fired place's odds: the rule exits no earlier than PD). ``exit_lodds = −inf`` exits at the
first fire (POMP's termination). An exit with j in view earns the found reward, any other
``wrong_exit_reward``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .kernel import (_LOW32, _ONE, _S32, M_HEIGHT, M_NODES, M_PARTS, M_STEPS, _below, _init_node,
                     _splitmix)

KIND_BACKGROUND, KIND_LOOKALIKE, KIND_TARGET = 0, 1, 2
#: places a simulation tracks at most (root places that fired + places that fire in it)
MAX_TRACKED = 16
_INV53 = 1.0 / 9007199254740992.0
_S11 = np.uint64(11)


@njit(cache=True, nogil=True)
def _unit(z):
    """A uniform float in [0, 1) from 64 random bits (the top 53)."""
    return np.float64(z >> _S11) * _INV53


@njit(cache=True, nogil=True)
def _logaddexp(a, b):
    if a == -np.inf:
        return b
    if b == -np.inf:
        return a
    m = a if a > b else b
    return m + np.log(np.exp(a - m) + np.exp(b - m))


@njit(cache=True, nogil=True)
def _lodds(loc, dt, dla, dbg, prior_lodds, la0, bg0, log_pi, log_1mpi):
    """Log-odds that the target is at ``loc`` after the simulated views (module docstring)."""
    a0 = _logaddexp(log_pi + la0[loc], log_1mpi + bg0[loc])
    a1 = _logaddexp(log_pi + la0[loc] + dla, log_1mpi + bg0[loc] + dbg)
    return prior_lodds[loc] + dt - (a1 - a0)


@njit(cache=True, nogil=True)
def _evidence(t, fire, loc, p, j_in, ex, r_tab, det, prior_lodds, la0, bg0, t_ev):
    """Add one view of tracked place ``t`` (fired or not) to its evidence; the exit code."""
    r = min(max(r_tab[loc, p], 1e-6), 1.0 - 1e-6)
    if not fire:
        t_ev[t, 0] += np.log1p(-r)
        t_ev[t, 1] += det[4]
        t_ev[t, 2] += det[6]
        return ex
    t_ev[t, 0] += np.log(r)
    t_ev[t, 1] += det[3]
    t_ev[t, 2] += det[5]
    if ex == 0 and _lodds(loc, t_ev[t, 0], t_ev[t, 1], t_ev[t, 2], prior_lodds, la0, bg0,
                          det[7], det[8]) >= det[9]:
        return 1 if j_in else 2
    return ex


@njit(cache=True, nogil=True)
def _track(loc, kind, t_loc, t_kind, t_ev, n_t):
    """Start tracking ``loc``; the new count (unchanged when the set is full: −1 index)."""
    if n_t >= t_loc.shape[0]:
        return n_t, -1
    t_loc[n_t], t_kind[n_t] = loc, kind
    t_ev[n_t, 0] = t_ev[n_t, 1] = t_ev[n_t, 2] = 0.0
    return n_t + 1, n_t


@njit(cache=True, nogil=True)
def observe_step(p, j, s, seen, r_tab, fov_ptr, fov_idx, det, prior_lodds, la0, bg0,
             t_loc, t_kind, t_ev, n_t):
    """One simulated observation at pose ``p``: (rng state, o, exit, tracked count).

    ``det`` = (f, q, b, log q, log(1 − q), log b, log(1 − b), log π, log(1 − π),
    exit log-odds). ``t_ev[t]`` = (Σ log r or log(1 − r), Σ log q …, Σ log b …) of the
    t-th tracked place over this simulation's views since it was first tracked. exit: 0
    none, 1 with j in view, 2 elsewhere.
    """
    w = p >> 6
    bit = _ONE << np.uint64(p & 63)
    j_in = (seen[j, w] & bit) != 0
    fired_j = False
    if j_in:
        s, z = _splitmix(s)
        fired_j = _unit(z) < r_tab[j, p]
    s, z = _splitmix(s)
    fp_loc = -1
    if _unit(z) < det[0]:  # a false positive somewhere in view, at the per-frame rate f
        cnt = fov_ptr[p + 1] - fov_ptr[p]
        if cnt > 0:
            fp_loc = fov_idx[fov_ptr[p] + _below(z & _LOW32, cnt)]
    if fp_loc == j:
        fired_j = True
        fp_loc = -1
    any_fire = fired_j
    j_tracked = False
    ex = 0
    for t in range(n_t):
        loc = t_loc[t]
        if (seen[loc, w] & bit) == 0:
            continue
        kind = t_kind[t]
        if kind == KIND_TARGET:
            fire = fired_j
            j_tracked = True
        elif loc == fp_loc:
            fire = True
            fp_loc = -1
        else:
            s, z = _splitmix(s)
            fire = _unit(z) < (det[1] if kind == KIND_LOOKALIKE else det[2])
        any_fire = any_fire or fire
        ex = _evidence(t, fire, loc, p, j_in, ex, r_tab, det, prior_lodds, la0, bg0, t_ev)
    if fired_j and not j_tracked:
        n_t, t = _track(j, KIND_TARGET, t_loc, t_kind, t_ev, n_t)
        if t >= 0:
            ex = _evidence(t, True, j, p, j_in, ex, r_tab, det, prior_lodds, la0, bg0, t_ev)
        elif ex == 0 and det[9] == -np.inf:
            ex = 1
    if fp_loc >= 0:
        any_fire = True
        # the new place's type given this one fire: P(la | h, fire) ∝ P(la | h) q
        la = np.exp(det[7] + la0[fp_loc] + det[3])
        bg = np.exp(det[8] + bg0[fp_loc] + det[5])
        s, z = _splitmix(s)
        kind = KIND_LOOKALIKE if _unit(z) * (la + bg) < la else KIND_BACKGROUND
        n_t, t = _track(fp_loc, kind, t_loc, t_kind, t_ev, n_t)
        if t >= 0:
            ex = _evidence(t, True, fp_loc, p, j_in, ex, r_tab, det, prior_lodds, la0, bg0, t_ev)
        elif ex == 0 and det[9] == -np.inf:
            ex = 1 if j_in else 2
    return s, 1 if any_fire else 0, ex, n_t


@njit(cache=True, nogil=True)
def _select(node, p, nl, acts, node_n, ch_n, ch_q, ucb_tab, ucb_c, random_untried, s):
    """UCB1 over the legal actions, an untried one first (as :func:`.kernel.simulate`)."""
    if random_untried:
        n_untried = 0
        for i in range(nl):
            if ch_n[node, acts[p, i]] == 0:
                n_untried += 1
        if n_untried > 0:
            s, z = _splitmix(s)
            r = _below(z & _LOW32, n_untried)
            for i in range(nl):
                if ch_n[node, acts[p, i]] == 0:
                    if r == 0:
                        return i, s
                    r -= 1
    n_tab = ucb_tab.shape[1]
    nn = node_n[node]
    explore = ucb_c * (ucb_tab[0, nn] if nn < n_tab else np.sqrt(np.log(nn)))
    best = -np.inf
    a = 0
    for i in range(nl):
        bb = acts[p, i]
        nb = ch_n[node, bb]
        if nb == 0:
            return i, s
        if nb < n_tab:
            v = ch_q[node, bb] * ucb_tab[1, nb] + explore * ucb_tab[2, nb]
        else:
            v = ch_q[node, bb] / nb + explore / np.sqrt(nb)
        if v > best:
            best = v
            a = i
    return a, s


@njit(cache=True, nogil=True)
def simulate_detector(succ, acts, nlegal, roll, roll_uniform, seen, rewards, ucb_tab, discount, ucb_c,
                      max_depth, expand_count, track_visits, random_untried, particles, root_pose,
                      visited_bits, rng_state, n_sims, r_tab, fov_ptr, fov_idx, det, prior_lodds, la0, bg0,
                      hot_loc, hot_pla, wrong_exit_reward, node_n, node_head, node_cnt, ch_n, ch_q,
                      ch_child, part_val, part_next, meta):
    """Up to ``n_sims`` simulations with calibrated observations (module docstring); the
    arguments before ``r_tab`` and the return value are :func:`.kernel.simulate`'s."""
    n_part = particles.shape[0]
    n_act = ch_n.shape[1]
    vis = visited_bits.copy()
    path_node = np.empty(max_depth + 1, np.int64)
    path_act = np.empty(max_depth + 1, np.int64)
    path_r = np.empty(max_depth + 1, np.float64)
    t_loc = np.empty(MAX_TRACKED, np.int64)
    t_kind = np.empty(MAX_TRACKED, np.int64)
    t_ev = np.empty((MAX_TRACKED, 3), np.float64)
    cap_nodes = node_n.shape[0]
    cap_parts = part_val.shape[0]
    roll_w = roll.shape[1]
    n_hot = min(hot_loc.shape[0], MAX_TRACKED)
    n_nodes = meta[M_NODES]
    n_parts = meta[M_PARTS]
    height = meta[M_HEIGHT]
    s = rng_state[0]
    steps = 0
    done = 0
    while done < n_sims:
        if n_nodes + 1 > cap_nodes or n_parts + height + 2 > cap_parts:
            break
        s, z = _splitmix(s)
        j = particles[_below(z & _LOW32, n_part)]
        if track_visits:
            for w in range(vis.shape[0]):
                vis[w] = visited_bits[w]
        n_t = n_hot
        for t in range(n_hot):  # the root's places that fired, each with its type drawn
            t_loc[t] = hot_loc[t]
            t_ev[t, 0] = t_ev[t, 1] = t_ev[t, 2] = 0.0
            if hot_loc[t] == j:
                t_kind[t] = KIND_TARGET
            else:
                s, z = _splitmix(s)
                t_kind[t] = KIND_LOOKALIKE if _unit(z) < hot_pla[t] else KIND_BACKGROUND
        node = 0
        p = root_pose
        depth = 0
        plen = 0
        tail = 0.0
        while True:
            if depth > 0:
                part_val[n_parts] = j
                part_next[n_parts] = node_head[node]
                node_head[node] = n_parts
                node_cnt[node] += 1
                n_parts += 1
            nl = nlegal[p]
            if depth >= max_depth or nl == 0:
                break
            a, s = _select(node, p, nl, acts, node_n, ch_n, ch_q, ucb_tab, ucb_c, random_untried, s)
            act = acts[p, a]
            p2 = succ[p, a]
            w = p2 >> 6
            bit = _ONE << np.uint64(p2 & 63)
            rev = 1 if (vis[w] & bit) != 0 else 0
            if track_visits:
                vis[w] |= bit
            s, o, ex, n_t = observe_step(p2, j, s, seen, r_tab, fov_ptr, fov_idx, det, prior_lodds, la0, bg0,
                                     t_loc, t_kind, t_ev, n_t)
            path_node[plen] = node
            path_act[plen] = act
            path_r[plen] = rewards[rev] if ex == 0 else (rewards[2 + rev] if ex == 1 else wrong_exit_reward)
            plen += 1
            depth += 1
            if ex != 0:
                break
            col = act + o * n_act
            child = ch_child[node, col]
            if child < 0 and ch_n[node, act] + 1 >= expand_count:
                child = n_nodes
                _init_node(child, node_n, node_head, node_cnt, ch_n, ch_q, ch_child)
                ch_child[node, col] = child
                n_nodes += 1
                if depth > height:
                    height = depth
            p = p2
            if child < 0:
                disc = 1.0
                while depth < max_depth:
                    s, z = _splitmix(s)
                    if roll_uniform:
                        p = roll[p, _below(z & _LOW32, roll_w)]
                    else:
                        nl = nlegal[p]
                        p = roll[p, _below(z & _LOW32, nl)] if nl > 0 else -1
                    if p < 0:
                        break
                    w = p >> 6
                    bit = _ONE << np.uint64(p & 63)
                    rev = 1 if (vis[w] & bit) != 0 else 0
                    s, o, ex, n_t = observe_step(p, j, s, seen, r_tab, fov_ptr, fov_idx, det, prior_lodds, la0,
                                             bg0, t_loc, t_kind, t_ev, n_t)
                    tail += disc * (rewards[rev] if ex == 0 else (rewards[2 + rev] if ex == 1
                                                                 else wrong_exit_reward))
                    depth += 1
                    if ex != 0:
                        break
                    if track_visits:
                        vis[w] |= bit
                    disc *= discount
                break
            node = child
        g = tail
        node_n[0] += 1
        for i in range(plen - 1, -1, -1):
            g = path_r[i] + discount * g
            nd = path_node[i]
            bb = path_act[i]
            ch_n[nd, bb] += 1
            ch_q[nd, bb] += g
            if i > 0:
                node_n[nd] += 1
        if plen > 0 and path_node[plen - 1] != node:
            node_n[node] += 1
        steps += depth
        done += 1
    rng_state[0] = s
    meta[M_NODES] = n_nodes
    meta[M_PARTS] = n_parts
    meta[M_HEIGHT] = height
    meta[M_STEPS] += steps
    return done
