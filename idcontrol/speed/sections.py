"""The controller sections of a speed run (linear MPC, nonlinear MPC) and the fit times.

Each controller section runs, for one task and one noise level: the closed loop whose
states are solved, an untimed reference pass (the exact answers, and the plans that
say which states have active bounds), then the timed passes of every peer, each pass
with freshly built peers (:func:`~idcontrol.speed.passes.passes`).
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

from ..control import TASKS, controller_class, make_controller
from ..control._osqp import osqp_settings
from ..envs import default_task, task_plant
from ..errors import IdcontrolError
from ..experiment import Experiment, collect_training_data
from ..models import identify
from .config import STATE_KINDS, SpeedConfig
from .passes import IdcontrolPeer, Peer, closed_loop_states, input_range, options_text, passes, state_kinds
from .peers import (
    CondensedDAQP,
    DoMPC,
    HandNLP,
    NaiveOSQP,
    SparseQP,
    daqp_available,
    dompc_available,
    exact_first_input,
    ipopt_options,
)
from .records import FitTiming, PeerRecord, Ratio, StateKinds, make_timing, same_answer

#: options that make idcontrol's "mpc" its near-limit variant, tried in order (the first the controller has)
MPC_FAST_CANDIDATES = ({"qp_solver": "daqp"},)
#: options that make idcontrol's "nmpc" its fast mode (a real-time iteration), tried in order
NMPC_FAST_CANDIDATES = ({"solver": "rti"}, {"mode": "rti"}, {"rti": True}, {"solver": "sqp_rti"})


def supports(kind: str, options: dict) -> bool:
    """Whether controller ``kind`` has the options ``options`` (fields of its Options dataclass, valid values)."""
    cls = controller_class(kind)
    names = {f.name for f in dataclasses.fields(cls.Options)}
    if not set(options) <= names:
        return False
    try:
        opts = cls.Options(**options)
        validate = getattr(opts, "_validate", None)
        if validate is not None:
            validate("idcontrol speed")
    except (IdcontrolError, TypeError, ValueError):
        return False
    return True


def fast_options(kind: str, given: dict | None, candidates) -> tuple[dict | None, str]:
    """``(options, note)``: the fast variant's options (``given``, else the first supported candidate)."""
    if given is not None:
        if not supports(kind, given):
            raise IdcontrolError(f"idcontrol speed: {kind} options {given!r}: expected options the controller "
                                 f"has, received ones it rejects")
        return dict(given), ""
    for cand in candidates:
        if supports(kind, cand):
            return dict(cand), ""
    tried = " or ".join(options_text(c) for c in candidates)
    return None, (f"idcontrol {kind!r} has no {tried} option in this build: its fast variant is not timed "
                  f"(give it with SpeedConfig.{'mpc' if kind == 'mpc' else 'nmpc'}_fast)")


def _idcontrol(kind, model, task, opts):
    return lambda: IdcontrolPeer(make_controller(kind, model, task, **opts))


def _same_options(kind, model, task, a: dict, b: dict) -> bool:
    ca, cb = make_controller(kind, model, task, **a), make_controller(kind, model, task, **b)
    return ca.options == cb.options


def _summaries(sec, task_name, noise, rec, peers, kinds):
    """Timings (one per peer and kind of state) and the peers' records."""
    timings, records = [], []
    for peer in peers:
        r = rec[peer.label]
        first = r.steps[0]
        for kind in STATE_KINDS:
            mask = kinds[kind]
            if not mask.any():
                continue
            wall, cpu, steps = r.pooled(mask)
            part_names = [name for name, _ in steps[0].parts] if steps else []
            parts = [(name, [dict(s.parts)[name] for s in steps]) for name in part_names]
            timings.append(make_timing(
                sec, task_name, peer.label, wall, cpu, noise=noise, kind=kind,
                solver=[s.solver_time for s in steps] if any(s.solver_time for s in steps) else None,
                iters=[s.iterations for s in steps] if any(s.iterations is not None for s in steps) else None,
                build=r.build[1:], failures=sum(not s.ok for s, m in zip(first, mask) if m), parts=parts))
        records.append(PeerRecord(section=sec, task=task_name, noise=noise, controller=peer.label,
                                  options=peer.options, object_ids=tuple(r.ids)))
    return timings, records


def _kinds_record(sec, task_name, noise, kinds):
    return StateKinds(section=sec, task=task_name, noise=noise,
                      counts=tuple((k, int(kinds[k].sum())) for k in STATE_KINDS))


# --- section: linear MPC -------------------------------------------------------------------------------

def linear_section(cfg: SpeedConfig, task_name: str, noise: float, log):
    """idcontrol's ``"mpc"`` against the bare condensed DAQP solve and the naive OSQP rebuild, on one task.

    Returns ``(timings, checks, peers, kinds, ratios, ratio records, notes)``.
    """
    task = TASKS[task_name]()
    plant = task_plant(task_name)
    model = identify("true", plant=plant)
    X = closed_loop_states("mpc", model, task, task_name, cfg.n_states, cfg.seed, noise)
    n = len(X)
    log(f"linear MPC, {task_name}, noise {noise:g}: {n} closed-loop states")
    notes = []
    osqp_opts = {"qp_solver": "osqp"} if supports("mpc", {"qp_solver": "osqp"}) else {}
    fast, why = fast_options("mpc", cfg.mpc_fast, MPC_FAST_CANDIDATES)
    if why:
        notes.append(why)

    # --- reference pass (untimed): the exact solution of the very QP the sparse OSQP MPC solved
    ref = make_controller("mpc", model, task, **osqp_opts)
    u_ex, plans_u, plans_x, ex_fail = [], [], [], 0
    for x in X:
        ref.act(x)
        ue, ok = exact_first_input(ref.qp_data())
        u_ex.append(ue), plans_u.append(ref.last_info.predicted_u), plans_x.append(ref.last_info.predicted_x)
        ex_fail += not ok
    if ex_fail:
        notes.append(f"{task_name}: the exact QP solve failed at {ex_fail} of {n} states")
    kinds = state_kinds(X, plans_u, plans_x, task, plant)

    # --- the peers, each built afresh for every pass
    default = make_controller("mpc", model, task)
    peers = [Peer("idcontrol mpc (defaults)", options_text(default.options), _idcontrol("mpc", model, task, {}))]
    if osqp_opts and not _same_options("mpc", model, task, osqp_opts, {}):
        o = make_controller("mpc", model, task, **osqp_opts).options
        peers.append(Peer("idcontrol mpc (qp_solver=osqp)", options_text(o), _idcontrol("mpc", model, task, osqp_opts)))
    if fast is not None:
        if _same_options("mpc", model, task, fast, {}):
            notes.append(f"idcontrol mpc's defaults are its fast variant ({options_text(fast)})")
        else:
            o = make_controller("mpc", model, task, **fast).options
            peers.append(Peer(f"idcontrol mpc ({options_text(fast)})", options_text(o),
                              _idcontrol("mpc", model, task, fast)))
    sparse_ctrl = make_controller("mpc", model, task, **osqp_opts)
    qp = SparseQP(sparse_ctrl)
    settings = osqp_settings(sparse_ctrl.options, "idcontrol speed")
    missing = daqp_available()
    if missing:
        notes.append(missing)
    else:
        peers.append(Peer("bare condensed DAQP (near-limit reference)", CondensedDAQP.describe(),
                          lambda: CondensedDAQP(qp)))
    peers.append(Peer("naive OSQP rebuild (assembly + setup + solve every step)",
                      "OSQP " + options_text(settings), lambda: NaiveOSQP(qp, settings)))

    rec = passes(peers, X, cfg.repeats)
    sec = "linear MPC"
    timings, records = _summaries(sec, task_name, noise, rec, peers, kinds)
    u_range = input_range(task)
    checks = [same_answer(sec, task_name, p.label, "exact QP (DAQP)", rec[p.label].u, u_ex, u_range, noise)
              for p in peers]
    bare = "bare condensed DAQP (near-limit reference)"
    ratios = _ratios(rec, peers, kinds, bare)
    ratios_rows = ratio_rows(sec, task_name, noise, ratios, bare)
    return timings, checks, records, [_kinds_record(sec, task_name, noise, kinds)], ratios, ratios_rows, notes


def ratio_rows(section, task, noise, table: dict, reference: str) -> list[Ratio]:
    """The :class:`Ratio` records of a ``_ratios`` table."""
    return [Ratio(section=section, task=task, noise=noise, kind=kind, peer=label, reference=reference,
                  median=m, p95=p) for label, by in table.items() if label != reference
            for kind, (m, p) in by.items()]


def _ratios(rec, peers, kinds, reference: str) -> dict:
    """``{label: {kind: (median ratio, p95 ratio)}}`` of every peer's step time to ``reference``'s."""
    if reference not in rec:
        return {}
    out = {}
    for p in peers:
        out[p.label] = {}
        for kind in ("all", "transient"):
            mask = kinds[kind]
            if not mask.any():
                continue
            a, b = rec[p.label].pooled(mask)[0], rec[reference].pooled(mask)[0]
            out[p.label][kind] = (float(np.median(a) / np.median(b)),
                                  float(np.percentile(a, 95) / np.percentile(b, 95)))
    return out


# --- section: nonlinear MPC ----------------------------------------------------------------------------

def nmpc_section(cfg: SpeedConfig, task_name: str, noise: float, log):
    """idcontrol's ``"nmpc"`` (IPOPT, and its fast mode where it has one) against the same NLP by hand and do-mpc.

    Returns ``(timings, checks, peers, kinds, ratios, ratio records, notes)``.
    """
    task = TASKS[task_name]()
    plant = task_plant(task_name)
    model = identify("true", plant=plant)
    X = closed_loop_states("nmpc", model, task, task_name, cfg.n_states, cfg.seed, noise)
    n = len(X)
    log(f"nonlinear MPC, {task_name}, noise {noise:g}: {n} closed-loop states")
    notes = []
    fast, why = fast_options("nmpc", cfg.nmpc_fast, NMPC_FAST_CANDIDATES)
    if why:
        notes.append(why)

    # --- reference pass (untimed): a tightly converged IPOPT solve at every state
    ref = make_controller("nmpc", model, task, solver="ipopt", tol=1e-10, max_iter=1000)
    ref.reset()
    u_ref, plans_u, plans_x, ref_fail = [], [], [], 0
    for x in X:
        u_ref.append(np.asarray(ref.act(x), dtype=float))
        plans_u.append(ref.last_info.predicted_u), plans_x.append(ref.last_info.predicted_x)
        ref_fail += ref.last_info.fallback is not None
    if ref_fail:
        notes.append(f"{task_name}: the converged reference fell back at {ref_fail} of {n} states")
    kinds = state_kinds(X, plans_u, plans_x, task, plant)

    default = make_controller("nmpc", model, task)
    ipopt = default if default.options.solver == "ipopt" else make_controller("nmpc", model, task, solver="ipopt")
    same = ipopt_options(ipopt)          # what idcontrol gives IPOPT: the hand-written NLP and do-mpc get it too
    peers = [Peer(f"idcontrol nmpc (defaults, {default.options.solver})", options_text(default.options),
                  _idcontrol("nmpc", model, task, {}))]
    if ipopt is not default:
        peers.append(Peer("idcontrol nmpc (solver=ipopt)", options_text(ipopt.options),
                          _idcontrol("nmpc", model, task, {"solver": "ipopt"})))
    fast_label = None
    if fast is not None:
        o = make_controller("nmpc", model, task, **fast).options
        fast_label = f"idcontrol nmpc fast mode ({options_text(fast)})"
        peers.append(Peer(fast_label, options_text(o), _idcontrol("nmpc", model, task, fast)))
    peers.append(Peer("hand-written CasADi NLP (nlpsol IPOPT, idcontrol's options)", options_text(same),
                      lambda: HandNLP(ipopt, same)))
    dt = float(model.dt)
    missing = dompc_available()
    if missing:
        notes.append(missing)
    else:
        peers.append(Peer("do-mpc (idcontrol's IPOPT options, shifted warm start)",
                          options_text(DoMPC.solver_options(same)) + "; warm start: shifted previous solution",
                          lambda: DoMPC(ipopt, dt, X[0], same, shifted=True)))
        peers.append(Peer("do-mpc (its defaults)", options_text(DoMPC.solver_options(None))
                          + "; warm start: do-mpc's own (previous solution, not shifted)",
                          lambda: DoMPC(ipopt, dt, X[0], None, shifted=False)))
    rec = passes(peers, X, cfg.repeats)
    sec = "nonlinear MPC"
    timings, records = _summaries(sec, task_name, noise, rec, peers, kinds)
    u_range = input_range(task)
    checks = [same_answer(sec, task_name, p.label, "converged IPOPT (tol 1e-10)", rec[p.label].u, u_ref, u_range,
                          noise) for p in peers]
    hand = "hand-written CasADi NLP (nlpsol IPOPT, idcontrol's options)"
    ratios = {"fast": fast_label, "hand": hand,
              "dompc": None if missing else "do-mpc (idcontrol's IPOPT options, shifted warm start)",
              "missing": missing or "", "table": {}}
    if fast_label is not None:
        ratios["table"] = _ratios(rec, peers, kinds, fast_label)
    ratios_rows = ratio_rows(sec, task_name, noise, _ratios(rec, peers, kinds, hand), hand)
    return timings, checks, records, [_kinds_record(sec, task_name, noise, kinds)], ratios, ratios_rows, notes


# --- section: fit times --------------------------------------------------------------------------------

def fit_section(cfg: SpeedConfig, log):
    """Fit time of each identification method on each plant and data size."""
    fits = []
    for plant in cfg.fit_plants:
        task = default_task(plant)        # the data does not depend on the task
        data = {}
        for size in sorted(set(cfg.fit_sizes) | {min(100, min(cfg.fit_sizes))}):
            episodes = max(1, size // 500)
            data[size] = (collect_training_data(Experiment(plant=plant, task=task, n_train=size,
                                                           n_episodes=episodes, seed=cfg.seed)), episodes)
        small = data[min(data)][0]
        for method in cfg.fit_methods:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                identify(method, small)          # one-off imports (pysindy, pykoopman/torch, sklearn) not timed
            for size in cfg.fit_sizes:
                trajs, episodes = data[size]
                times = []
                for _ in range(cfg.fit_repeats):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        t0 = time.perf_counter()
                        identify(method, trajs)
                        times.append(time.perf_counter() - t0)
                fits.append(FitTiming(plant=plant, method=method, n_samples=sum(t.n_steps for t in trajs),
                                      n_episodes=episodes, median_s=float(np.median(times)),
                                      min_s=float(np.min(times)), repeats=cfg.fit_repeats))
                log(f"fit {method} on {plant}, {size} samples: {np.median(times):.3g} s")
    return fits
