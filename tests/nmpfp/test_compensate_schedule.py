"""How compensate() schedules an axis' chunks: in order, each from the state before it,
later ones solved from rest ahead of time on idle workers; the result never depends on it."""

from __future__ import annotations

import concurrent.futures as cf
import threading
from pathlib import Path

import numpy as np
import pytest

from postproc.canon import Reference
from postproc.config import load_machine
from postproc.errors import SolverError
from postproc.nmpfp import compensate as comp_mod
from postproc.nmpfp.compensate import compensate, split_at_rests

MACHINE = load_machine(Path(__file__).parents[2] / "machines" / "mill.yaml")


def _starts_after_rests(n_moves: int = 4) -> Reference:
    """X: short moves, back and forth, each after a rest long enough to cut the axis
    there; Y and Z still (one chunk each, solved at once)."""
    t = np.arange(300) / 300
    blocks = [np.zeros(50)]
    for i in range(n_moves):
        amp = 0.2 + 0.1 * i
        blocks += [amp * 0.5 * (1.0 - np.cos(2.0 * np.pi * t)) * (-1) ** i,
                   np.zeros(MACHINE.nmpfp.rest_samples + 40)]
    X = np.concatenate(blocks)
    n = X.shape[0]
    R = np.column_stack([X, np.full(n, 2.0), np.full(n, -1.0)])
    return Reference(t_s=np.arange(n) * 1e-3, position_mm=R, line=np.zeros(n, dtype=np.int64),
                     sample_period_s=1e-3)


def _spy(monkeypatch) -> list:
    """Record (axis, start, from rest) of every chunk solve compensate() runs in this process."""
    calls, lock, real = [], threading.Lock(), comp_mod._task

    def task(args):
        with lock:
            calls.append((args[4], args[5], args[7] is None))
        return real(args)

    monkeypatch.setattr(comp_mod, "_task", task)
    return calls


@pytest.mark.slow
def test_chains_give_the_sequential_plan_for_any_workers(monkeypatch):
    ref = _starts_after_rests()
    chunks = split_at_rests(ref.position_mm[:, 0], MACHINE.nmpfp)
    assert len(chunks) == 4          # a cut before every move but the first
    calls = _spy(monkeypatch)
    # which starts count as settled, by a rule on the state alone: the real rule rarely
    # holds on short test moves, and the schedule must meet both kinds of start
    monkeypatch.setattr(comp_mod, "_settled", lambda x, R_s: x[0] > R_s)
    one = compensate(ref, MACHINE)
    sequential = list(calls)
    # in order, once each: every chunk of every axis solved exactly one time
    assert sorted(sequential) == sorted(set(sequential))
    assert len(sequential) == len(chunks) + 2
    kept_from_rest = {c for c in sequential if c[1] > 0 and c[2]}
    assert kept_from_rest and 0 < one.stats["chunks_resolved"] < len(chunks) - 1
    for workers in (2, 3):
        calls.clear()
        with cf.ThreadPoolExecutor(max_workers=workers) as ex:
            other = compensate(ref, MACHINE, executor=ex, jobs=workers)
        np.testing.assert_array_equal(other.u_c_V, one.u_c_V)
        np.testing.assert_array_equal(other.error_comp_um, one.error_comp_um)
        assert other.stats["chunks_resolved"] == one.stats["chunks_resolved"]
        # the chunks kept from rest are solved from rest here too (ahead of time or not)
        assert kept_from_rest <= {c for c in calls if c[1] > 0 and c[2]}
        if workers == 3:
            # Y and Z end at once: the idle workers start X's later chunks from rest
            assert len([c for c in calls if c[0] == 0 and c[1] > 0 and c[2]]) >= 2


def test_a_failing_chunk_stops_the_chains(monkeypatch):
    ref = _starts_after_rests(3)
    cuts = [s for s, _ in split_at_rests(ref.position_mm[:, 0], MACHINE.nmpfp)]
    real = comp_mod._task
    seen = []

    def task(args):
        seen.append((args[5], args[7] is None))
        if args[4] == 0 and args[5] == cuts[1]:
            raise SolverError("chunk failed on purpose")
        return real(args)

    monkeypatch.setattr(comp_mod, "_task", task)
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        with pytest.raises(SolverError, match="on purpose"):
            compensate(ref, MACHINE, executor=ex, jobs=2)
    # X's chain ends at the failing chunk: the next is never solved from its actual state
    # (only, perhaps, from rest ahead of time)
    assert (cuts[2], False) not in seen


def test_a_chain_continues_the_state_simulation_from_the_last_cut(monkeypatch):
    """The state at each cut, simulated on from the previous cut's, is the whole-run
    simulation's to the bit, and costs only the samples in between."""
    from postproc.drive.model import machine_models

    ref = _starts_after_rests()
    R = ref.position_mm[:, 0]
    cuts = [s for s, _ in split_at_rests(R, MACHINE.nmpfp)][1:]
    model = machine_models(MACHINE)[0]
    u_c = np.zeros(R.shape[0])
    for s, e in split_at_rests(R, MACHINE.nmpfp):
        u_c[s:e] = comp_mod.solve_chunk(model, MACHINE.nmpfp, R[s:e].copy(), "daqp").u_c_V
    lengths, real = [], comp_mod.simulate_axis
    monkeypatch.setattr(comp_mod, "simulate_axis",
                        lambda m, R_mm, *a, **k: (lengths.append(R_mm.shape[0]),
                                                  real(m, R_mm, *a, **k))[1])
    since = None
    for s in cuts:
        full = comp_mod._rest_states(model, MACHINE.nmpfp, R, u_c, s)
        lengths.clear()
        inc = comp_mod._rest_states(model, MACHINE.nmpfp, R, u_c, s, since=since)
        np.testing.assert_array_equal(inc[0], full[0])
        np.testing.assert_array_equal(inc[1], full[1])
        assert lengths == [s + 1 - (0 if since is None else since[0])]
        since = (s, inc[0])


def test_on_idle_is_called_once_when_a_worker_has_nothing_to_do():
    ref = _starts_after_rests(2)
    seen = []
    compensate(ref, MACHINE, on_idle=lambda: seen.append("sequential"))
    assert seen == []                           # in this process: no workers to fill
    with cf.ThreadPoolExecutor(max_workers=8) as ex:
        # three chains and one later chunk from rest leave most of 8 workers idle
        compensate(ref, MACHINE, executor=ex, jobs=8, on_idle=lambda: seen.append("pool"))
    assert seen == ["pool"]


def test_kernels_are_loaded_once_before_a_local_pool_forks(monkeypatch):
    """compensate() on a local pool first loads the kernels here (its workers are forked
    at the first task and inherit them), once per process; the results are unchanged."""
    ref = _starts_after_rests(2)
    monkeypatch.setattr(comp_mod, "_KERNELS_LOADED", [False])
    solved = []
    real = comp_mod.solve_chunk

    def spy(model, cfg, R_mm, solver, *a, **k):
        solved.append(R_mm.shape[0])
        return real(model, cfg, R_mm, solver, *a, **k)

    monkeypatch.setattr(comp_mod, "solve_chunk", spy)
    with cf.ProcessPoolExecutor(2) as pool:
        with_pool = compensate(ref, MACHINE, executor=pool, jobs=2)
        assert comp_mod._KERNELS_LOADED[0] and len(solved) == 1    # the made-up chunk here
        compensate(ref, MACHINE, executor=pool, jobs=2)
        assert len(solved) == 1                                     # not again
    alone = compensate(ref, MACHINE)
    chunks = sum(len(split_at_rests(ref.position_mm[:, j], MACHINE.nmpfp)) for j in range(3))
    assert len(solved) == 1 + chunks    # jobs 1 solves every chunk here, and loads nothing
    np.testing.assert_array_equal(with_pool.u_c_V, alone.u_c_V)
