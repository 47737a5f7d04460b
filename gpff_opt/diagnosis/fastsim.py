"""A compiled simulator of a model *structure*, with the fitted parameters as inputs.

The nonlinear fit simulates the model hundreds of times with new parameter values.
:class:`~gpff_opt.plant.simulator.TrialSimulator` builds a new CasADi function (and an exact
:class:`~gpff_opt.plant.closed_loop.ClosedLoop`) for every new set of effect objects; here the
step is built once per structure (nominal axes + which candidates, in order) with the
parameter vector θ as a symbolic input, mapped over time (``mapaccum``) and over the trials of
a batch (``map``), and then called with numbers.

The step is the one of :mod:`gpff_opt.plant.simulator`
(:func:`~gpff_opt.plant.simulator.symbolic_step`: the same code, every effect term evaluated at
the previous sample, the same exact solution of the algebraic loop), so a model built with
:meth:`~gpff_opt.diagnosis.selection.ModelState.build` and simulated by :class:`TrialSimulator`
gives the same trials to rounding (checked in the tests).  The sensor noise input is dropped
(model runs are noise-free).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..errors import SolverError
from ..plant.effects import FunctionEffect
from ..plant.simulator import RestSolver, state_layout, symbolic_step
from .effects import AxisSpec

__all__ = ["SymEffect", "CompiledSim"]


#: an effect given by functions (for symbolic parameters); lives in :mod:`gpff_opt.plant.effects`
SymEffect = FunctionEffect


class CompiledSim:
    """Simulate a model structure for parameter vectors θ.

    Parameters
    ----------
    base : MachineModel
        The nominal model (its axes and effects are fixed numbers).
    cands : sequence of Candidate
        The fitted components in order; component j reads θ[offsets[j]:offsets[j] + n_j].
    sizes : sequence of int
        Parameter count of each component.
    """

    def __init__(self, base: Any, cands: Sequence[Any], sizes: Sequence[int]) -> None:
        import casadi as ca

        self.base = base
        self.n = n = base.n_axes
        Ts = base.Ts
        self.n_theta = int(sum(sizes))
        th = ca.SX.sym("theta", max(self.n_theta, 1))
        specs = []
        for ax in base.axes:
            m2 = sum(getattr(e, "m2", 0.0) for e in ax.effects if type(e).__name__ == "FlexibleMode")
            specs.append(AxisSpec(ax.mass + m2, ax.damping, ax.gain, list(ax.effects), m2))
        off = 0
        for c, k in zip(cands, sizes):
            c.apply_sym(specs[c.axis], th[off:off + k])
            off += k
        self.specs = specs
        ctrls = [C.to_ss() for C in base.controllers]
        n_xc = [A.shape[0] for A, _, _, _ in ctrls]
        n_eff = [[int(e.n_states) for e in s.effects] for s in specs]
        self.layout = state_layout(n, n_xc, n_eff, base.axes)
        self.nx, self.n_xc, self.n_eff = self.layout.nx, n_xc, n_eff
        # the step of TrialSimulator (no noise input), with the masses of the specs: the moving
        # mass without a flexible mode's second body, the damping clipped at zero; the plant
        # kinds and delays of the base model's axes
        axes = [(s.mass - s.m2, ca.fmax(s.damping, 0.0), s.gain, s.effects) for s in specs]
        X, p, X0, Xn, y_new, u_new = symbolic_step(axes, ctrls, Ts, n_eff, with_noise=False, plants=base.axes)
        # second output: only what the diagnosis reads (converting all states to numpy is slow)
        self._step = ca.Function("diag_step", [X, p, X0, th], [Xn, ca.vertcat(*y_new, *u_new)])
        # UNROLL samples per call of the time map: the same step composed UNROLL times as one SX
        # function (CasADi merges the common subexpressions).  The map's per-call overhead, not
        # the ~90 instructions of a step, dominates a one-sample map: 16 samples per call run
        # the 40 × 2000-sample target case 3× faster, with bit-identical results
        K = self.UNROLL
        PK = ca.SX.sym("p_block", p.size1(), K)
        Xk, outs = X, []
        for j in range(K):
            Xk, yu = self._step(Xk, PK[:, j], X0, th)
            outs.append(yu)
        self._step_block = ca.Function("diag_block", [X, ca.vec(PK), X0, th], [Xk, ca.vertcat(*outs)])
        self._n_in = int(p.size1())
        self._rest = RestSolver(axes, base.axes, base.controllers, Ts, self.layout, extra=th)
        self._maps: dict = {}

    #: samples per call of the compiled time map (see ``__init__``)
    UNROLL = 16

    def _batch_fn(self, n_blocks: int, nb: int):
        key = (n_blocks, nb)
        fn = self._maps.get(key)
        if fn is None:
            fn = self._step_block.mapaccum("diag_trial", n_blocks).map(nb)
            self._maps[key] = fn
        return fn

    #: call the compiled map through a CasADi ``FunctionBuffer`` (numpy arrays in and out, no
    #: DM conversion); False: the ordinary call, kept as the reference path (the tests compare them)
    use_buffer = True

    def _call(self, fn: Any, args: Sequence[np.ndarray], n_blocks: int, nb: int) -> np.ndarray:
        """Evaluate ``fn`` (the batch map) and return its second output (K·2n, nb·n_blocks).

        The ordinary call converts every input and output between numpy and CasADi DM matrices,
        which for the long outputs of the time map costs as much as the simulation; the buffer
        path binds numpy memory directly (column-major, every mapped input given in full)."""
        if not self.use_buffer:
            return np.asarray(fn(*args)[1].full(), float)
        key = ("buffer", n_blocks, nb)
        entry = self._maps.get(key)
        if entry is None:
            buf, trigger = fn.buffer()
            outs = [np.zeros(fn.nnz_out(j)) for j in range(fn.n_out())]
            for j, o in enumerate(outs):
                buf.set_res(j, o.data)
            entry = (buf, trigger, outs)
            self._maps[key] = entry
        buf, trigger, outs = entry
        bound = []
        for j, a in enumerate(args):
            a = np.asarray(a, float)
            rows, cols = fn.size1_in(j), fn.size2_in(j)
            if a.ndim < 2:
                a = a.reshape(-1, 1)
            if a.shape != (rows, cols):          # a shared input (θ): repeated for every call
                a = np.tile(a, (1, cols // a.shape[1]))
            flat = np.ravel(a, order="F").copy()
            bound.append(flat)                   # kept alive until the call returns
            buf.set_arg(j, flat.data)
        trigger()
        if buf.ret() != 0:
            raise SolverError(f"the compiled model simulation failed (CasADi return code {buf.ret()})")
        return np.ascontiguousarray(outs[1].reshape(fn.size2_out(1), fn.size1_out(1)).T)   # outs are reused

    def initial_state(self, x0: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
        """The state at the static equilibrium at ρ = ``x0`` of the model with parameters θ."""
        th = np.zeros(1) if theta is None or not self.n_theta else np.asarray(theta, float).reshape(-1)
        return self._rest.state(x0, th)

    def run(self, theta: np.ndarray, r: np.ndarray, f: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trials (N, n_b, n_axes) → error e = r − y and input u, for parameters ``theta``."""
        N, nb, n = r.shape
        K = self.UNROLL
        n_blocks = -(-N // K)
        fn = self._batch_fn(n_blocks, nb)
        # inputs (2n, nb, N) padded in time to whole blocks (the step is causal: the padding at
        # the end changes no earlier sample), then block j of trial b in column b·n_blocks + j,
        # sample i of the block in rows i·2n … (i + 1)·2n − 1 (vec of the (2n, K) block)
        P = np.concatenate([np.transpose(r, (2, 1, 0)), np.transpose(f, (2, 1, 0))], axis=0)
        if n_blocks * K != N:
            P = np.concatenate([P, np.repeat(P[:, :, -1:], n_blocks * K - N, axis=2)], axis=2)
        P = P.reshape(2 * n, nb, n_blocks, K).transpose(3, 0, 1, 2).reshape(K * 2 * n, nb * n_blocks)
        th = np.asarray(theta, float).reshape(-1) if self.n_theta else np.zeros(1)
        X0 = self._rest.states(positions, th)
        x0 = np.repeat(positions.T, n_blocks, axis=1)          # mapaccum maps every input over time
        yu = self._call(fn, (X0, P, x0, th), n_blocks, nb)
        out = yu.reshape(K, 2 * n, nb, n_blocks).transpose(1, 2, 3, 0).reshape(2 * n, nb, n_blocks * K)
        Y = out[0:n, :, :N].transpose(2, 1, 0)
        U = out[n:2 * n, :, :N].transpose(2, 1, 0)
        return r - Y, U
