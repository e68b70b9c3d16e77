"""The multi-run engine: up to LANES independent runs in one call, one run per SIMD lane.

Each run of a block is a lane of every state array (run index innermost),
and the step is written in LLVM vector values of LANES doubles or integers
(the vector types below), so that every operation of the step is one for
all runs. The arithmetic is the canonical step's (docs/strategy.md),
operation for operation as `zswarm.sim.engine` does it, so a run gives the
same bits here as alone (tests/parity/test_lanes.py). Everything runs in one
compiled function per block, without numba's runtime (the caller's arrays
hold state and scratch). docs/performance.md, "The multi-run engine".
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.core.typing.templates import AbstractTemplate, infer_global, signature
from numba.extending import intrinsic, lower_builtin, models, register_model

from zswarm.core import rng
from zswarm.core.constants import NONE, R_FLOOR
from zswarm.core.state import Agents, Targets, World
from zswarm.core.targets import turn_constants
from zswarm.params import Params
from zswarm.sim.engine import EngineResult, Trace

# Runs per block: 8 doubles fill a 512-bit register.
LANES = 8

# Up to this many agents a block may run (its membership masks are N^2
# LANES bytes, and its work grows as N^2).
MAX_AGENTS = 256

# Nothing here allocates (the caller's arrays hold state and scratch), so it
# is compiled without numba's runtime: no reference counts for the arrays
# each call is given.
_NO_NRT: dict[str, Any] = {"_nrt": False}

# Where a block pays against its runs one by one (tools/bench_sim.py
# measures both over N and k): a full block up to PAYS_UP_TO_N agents (at
# k = 20 about 2.3x at N = 50, 1.3x at 100, 1.1x at 128, 0.7x at 256), and a
# block of fewer runs up to SHORT_BLOCKS_UP_TO_N agents if it holds at least
# MIN_RUNS (it costs a full one: at N = 50 about as much as 4 runs alone).
PAYS_UP_TO_N = 128
SHORT_BLOCKS_UP_TO_N = 64
MIN_RUNS = 4

# The exponents d and d + 1 (at most 17) are taken bit by bit, as
# engine._power's loop takes them.
_POWER_BITS = 5

# ---------------------------------------------------------------------------
# LLVM vector values in numba: a float64, int64 and mask vector of LANES lanes.
# Arithmetic and comparisons are the scalar IEEE operations lane by lane
# (no fast-math flags: nothing is reordered or fused).


class _Vec(types.Type):
    def __init__(self, kind: str) -> None:
        self.kind = kind
        super().__init__(name=f"lanes.{kind}x{LANES}")


_F = _Vec("f64")
_I = _Vec("i64")
_M = _Vec("mask")
_ELEMENT = {"f64": ir.DoubleType(), "i64": ir.IntType(64), "mask": ir.IntType(1)}


def _vector_type(kind: str) -> ir.VectorType:
    return ir.VectorType(_ELEMENT[kind], LANES)


@register_model(_Vec)
class _VecModel(models.PrimitiveModel):
    def __init__(self, dmm: Any, fe_type: _Vec) -> None:
        super().__init__(dmm, fe_type, _vector_type(fe_type.kind))


def _same(args: tuple[Any, ...], kinds: tuple[str, ...]) -> bool:
    return len(args) == 2 and isinstance(args[0], _Vec) and args[0] == args[1] and args[0].kind in kinds


def _binary(op: Any, build: dict[str, Any]) -> None:
    kinds = tuple(build)

    @infer_global(op)
    class _Typing(AbstractTemplate):
        def generic(self, args, kws):  # type: ignore[no-untyped-def]
            if _same(args, kinds):
                return signature(args[0], *args)
            return None

    for kind, fn in build.items():

        @lower_builtin(op, _Vec(kind), _Vec(kind))
        def _lower(context, builder, sig, args, fn=fn):  # type: ignore[no-untyped-def]
            return fn(builder, *args)


_binary(operator.add, {"f64": lambda b, x, y: b.fadd(x, y), "i64": lambda b, x, y: b.add(x, y)})
_binary(operator.sub, {"f64": lambda b, x, y: b.fsub(x, y), "i64": lambda b, x, y: b.sub(x, y)})
_binary(operator.mul, {"f64": lambda b, x, y: b.fmul(x, y), "i64": lambda b, x, y: b.mul(x, y)})
_binary(operator.truediv, {"f64": lambda b, x, y: b.fdiv(x, y)})
_binary(operator.and_, {"i64": lambda b, x, y: b.and_(x, y), "mask": lambda b, x, y: b.and_(x, y)})
_binary(operator.or_, {"i64": lambda b, x, y: b.or_(x, y), "mask": lambda b, x, y: b.or_(x, y)})
_binary(operator.xor, {"i64": lambda b, x, y: b.xor(x, y), "mask": lambda b, x, y: b.xor(x, y)})


def _comparison(op: Any, pred: str) -> None:
    @infer_global(op)
    class _Typing(AbstractTemplate):
        def generic(self, args, kws):  # type: ignore[no-untyped-def]
            if _same(args, ("f64", "i64")):
                return signature(_M, *args)
            return None

    @lower_builtin(op, _F, _F)
    def _lower_f(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.fcmp_ordered(pred, *args)

    @lower_builtin(op, _I, _I)
    def _lower_i(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.icmp_signed(pred, *args)


for _op, _pred in (
    (operator.lt, "<"),
    (operator.le, "<="),
    (operator.gt, ">"),
    (operator.ge, ">="),
    (operator.eq, "=="),
    (operator.ne, "!="),
):
    _comparison(_op, _pred)


@infer_global(operator.invert)
class _InvertTyping(AbstractTemplate):
    def generic(self, args, kws):  # type: ignore[no-untyped-def]
        if len(args) == 1 and args[0] == _M:
            return signature(_M, _M)
        return None


@lower_builtin(operator.invert, _M)
def _lower_invert(context, builder, sig, args):  # type: ignore[no-untyped-def]
    return builder.xor(args[0], ir.Constant(_vector_type("mask"), [1] * LANES))


@infer_global(operator.neg)
class _NegTyping(AbstractTemplate):
    def generic(self, args, kws):  # type: ignore[no-untyped-def]
        if len(args) == 1 and args[0] == _F:
            return signature(_F, _F)
        return None


@lower_builtin(operator.neg, _F)
def _lower_neg(context, builder, sig, args):  # type: ignore[no-untyped-def]
    return builder.fneg(args[0])


def _address(context: Any, builder: Any, arrty: Any, arr: Any, index: Any) -> Any:
    ary = context.make_array(arrty)(context, builder, arr)
    return builder.gep(ary.data, [index])


_KIND_OF_DTYPE = {types.float64: "f64", types.int64: "i64"}


@intrinsic
def _ld(typingctx, arr, index):  # type: ignore[no-untyped-def]
    """LANES contiguous elements of a float64 or int64 array from flat index `index`."""
    kind = _KIND_OF_DTYPE[arr.dtype]

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        p = _address(context, builder, sig.args[0], args[0], args[1])
        return builder.load(builder.bitcast(p, ir.PointerType(_vector_type(kind))), align=8)

    return signature(_Vec(kind), arr, index), codegen


@intrinsic
def _st(typingctx, arr, index, value):  # type: ignore[no-untyped-def]
    """Store a vector at flat index `index` of a float64 or int64 array."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        p = _address(context, builder, sig.args[0], args[0], args[1])
        builder.store(args[2], builder.bitcast(p, ir.PointerType(args[2].type)), align=8)

    return signature(types.void, arr, index, value), codegen


@intrinsic
def _gather(typingctx, arr, index):  # type: ignore[no-untyped-def]
    """Lane r of the result is the float64 array's element index[r] (a flat index)."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        i64 = ir.IntType(64)
        base = builder.ptrtoint(ary.data, i64)
        spread = _broadcast(builder, base, _vector_type("i64"))
        offsets = builder.mul(args[1], _broadcast(builder, ir.Constant(i64, 8), _vector_type("i64")))
        ptrs = builder.inttoptr(builder.add(spread, offsets), ir.VectorType(ir.PointerType(), LANES))
        vt = _vector_type("f64")
        fn = cgutils.get_or_insert_function(
            builder.module,
            ir.FunctionType(vt, [ptrs.type, ir.IntType(32), _vector_type("mask"), vt]),
            f"llvm.masked.gather.v{LANES}f64.v{LANES}p0",
        )
        every = ir.Constant(_vector_type("mask"), [1] * LANES)
        return builder.call(fn, [ptrs, ir.Constant(ir.IntType(32), 8), every, ir.Constant(vt, ir.Undefined)])

    return signature(_F, arr, index), codegen


def _broadcast(builder: Any, value: Any, vt: ir.VectorType) -> Any:
    undef = ir.Constant(vt, ir.Undefined)
    one = builder.insert_element(undef, value, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(one, undef, ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES))


@intrinsic
def _ldm(typingctx, arr, index):  # type: ignore[no-untyped-def]
    """A mask from LANES int8 (0: false) of an array from flat index `index`."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        p = _address(context, builder, sig.args[0], args[0], args[1])
        vt = ir.VectorType(ir.IntType(8), LANES)
        v = builder.load(builder.bitcast(p, ir.PointerType(vt)), align=1)
        return builder.icmp_signed("!=", v, ir.Constant(vt, None))

    return signature(_M, arr, index), codegen


@intrinsic
def _stm(typingctx, arr, index, mask):  # type: ignore[no-untyped-def]
    """Store a mask as LANES int8 (-1 or 0) at flat index `index`."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        p = _address(context, builder, sig.args[0], args[0], args[1])
        vt = ir.VectorType(ir.IntType(8), LANES)
        builder.store(builder.sext(args[2], vt), builder.bitcast(p, ir.PointerType(vt)), align=1)

    return signature(types.void, arr, index, mask), codegen


@intrinsic
def _splat(typingctx, x):  # type: ignore[no-untyped-def]
    """Every lane x (a float gives a float64 vector, an integer an int64 one)."""
    kind = "f64" if isinstance(x, types.Float) else "i64"

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        vt = _vector_type(kind)
        v = context.cast(builder, args[0], sig.args[0], types.float64 if kind == "f64" else types.int64)
        undef = ir.Constant(vt, ir.Undefined)
        one = builder.insert_element(undef, v, ir.Constant(ir.IntType(32), 0))
        return builder.shuffle_vector(
            one, undef, ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES)
        )

    return signature(_Vec(kind), x), codegen


@intrinsic
def _sel(typingctx, mask, a, b):  # type: ignore[no-untyped-def]
    """Lane by lane: a where mask, else b."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.select(*args)

    return signature(a, mask, a, b), codegen


@intrinsic
def _sqrt(typingctx, a):  # type: ignore[no-untyped-def]
    """The correctly rounded square root of each lane (as math.sqrt)."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        vt = args[0].type
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(vt, [vt]), f"llvm.sqrt.v{LANES}f64"
        )
        return builder.call(fn, args)

    return signature(_F, a), codegen


@intrinsic
def _bits(typingctx, a):  # type: ignore[no-untyped-def]
    """The lanes' bits read as int64: non-negative doubles order like them."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], _vector_type("i64"))

    return signature(_I, a), codegen


@intrinsic
def _to_float(typingctx, a):  # type: ignore[no-untyped-def]
    """Each int64 lane as a double (exact below 2**53)."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.sitofp(args[0], _vector_type("f64"))

    return signature(_F, a), codegen


@intrinsic
def _lshr(typingctx, a, count):  # type: ignore[no-untyped-def]
    """Each int64 lane shifted right, filling with zeros (uint64's >>)."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        vt = _vector_type("i64")
        n = context.cast(builder, args[1], sig.args[1], types.int64)
        undef = ir.Constant(vt, ir.Undefined)
        one = builder.insert_element(undef, n, ir.Constant(ir.IntType(32), 0))
        spread = builder.shuffle_vector(
            one, undef, ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES)
        )
        return builder.lshr(args[0], spread)

    return signature(_I, a, count), codegen


@intrinsic
def _any(typingctx, mask):  # type: ignore[no-untyped-def]
    """Whether some lane is true."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        bits = builder.bitcast(args[0], ir.IntType(LANES))
        return builder.icmp_unsigned("!=", bits, ir.Constant(ir.IntType(LANES), 0))

    return signature(types.boolean, mask), codegen


@intrinsic
def _all(typingctx, mask):  # type: ignore[no-untyped-def]
    """Whether every lane is true."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        bits = builder.bitcast(args[0], ir.IntType(LANES))
        return builder.icmp_unsigned("==", bits, ir.Constant(ir.IntType(LANES), (1 << LANES) - 1))

    return signature(types.boolean, mask), codegen


@intrinsic
def _lane(typingctx, mask, r):  # type: ignore[no-untyped-def]
    """Lane r of a mask."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        r32 = builder.trunc(args[1], ir.IntType(32))
        return builder.extract_element(args[0], r32)

    return signature(types.boolean, mask, r), codegen


@numba.njit(cache=True, inline="always")
def _vmax(a, b):  # type: ignore[no-untyped-def]
    # numba's max(a, b), lane by lane: b where b > a, else a
    return _sel(b > a, b, a)


@numba.njit(cache=True, inline="always")
def _vmin(a, b):  # type: ignore[no-untyped-def]
    # numba's min(a, b), lane by lane: b where b < a, else a
    return _sel(b < a, b, a)


# ---------------------------------------------------------------------------
# Parameters: the engine's packed values, one array per block, each value
# once per lane as a vector (rows below) and once per run for the scalar
# target code (a row per run).

(P_L, P_RHO, P_VA, P_VO, P_OMEGA, P_C, P_ARMIN, P_ARMAX, P_DTRACK, P_DEXPLORE, P_ALPHA_K,
 P_WR, P_TURN, P_COS, P_SIN) = range(15)  # fmt: skip
(Q_K, Q_M, Q_D, Q_EVASIVE, Q_COAST, Q_RELAY, Q_NORMALISE, Q_TLIMIT, Q_TEVADE,
 Q_WPERIOD, Q_BOUNDED, Q_J) = range(12)  # fmt: skip


def _pack(params: Params) -> tuple[list[float], list[int]]:
    cos_l, sin_l = turn_constants(params)
    fp = [
        params.arena,
        params.radius,
        params.v_agent,
        params.v_target,
        params.omega,
        params.c,
        params.a_r_min,
        params.a_r_max,
        params.delta_track,
        params.delta_explore,
        math.sqrt(math.pi / params.k),
        params.waypoint_radius,
        params.turn_limit,
        cos_l,
        sin_l,
    ]
    ip = [
        params.k,
        params.memory,
        params.d,
        params.policy == "evasive",
        params.evasion == "coast",
        params.share == "relay",
        params.speed_limit == "normalise",
        params.t_limit,
        params.t_evade,
        params.waypoint_period,
        params.a_r_rule == "bounded",
        params.n_targets,
    ]
    return fp, [int(v) for v in ip]


# ---------------------------------------------------------------------------
# The targets of one lane: engine._move_targets with the agents read from
# lane r of the (N, LANES) position arrays (the same operations), the count
# of agents near each target taken for all lanes at once (_count_near).

_GOLDEN = np.uint64(rng.GOLDEN)
_MUL1 = np.uint64(rng.MUL1)
_MUL2 = np.uint64(rng.MUL2)
_S11 = np.uint64(11)
_S27 = np.uint64(27)
_S30 = np.uint64(30)
_S31 = np.uint64(31)
_TWO_M53 = 1.0 / 9007199254740992.0


@numba.njit(cache=True, inline="always")
def _mix64(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> _S30)) * _MUL1
    z = (z ^ (z >> _S27)) * _MUL2
    return z ^ (z >> _S31)


@numba.njit(cache=True)
def _uniform(key: np.uint64, entity: int, counter: int) -> float:
    z = _mix64(key ^ (np.uint64(entity) * _GOLDEN))
    z = _mix64(z + np.uint64(counter) * _GOLDEN)
    return float(z >> _S11) * _TWO_M53


@numba.njit(cache=True, inline="always")
def _power(base: float, d: int) -> float:
    out = 1.0
    b = base
    e = d
    while e > 0:
        if e & 1:
            out = out * b
        b = b * b
        e >>= 1
    return out


@numba.njit(cache=True, inline="always")
def _pair_weight(r: float, d: int) -> float:
    return _power(1.0 / max(r, R_FLOOR), d + 1)


@numba.njit(cache=True, **_NO_NRT)
def _reflect(y, h, m, L):  # type: ignore[no-untyped-def]
    for a in range(2):
        if y[m, a] < 0.0:
            y[m, a] = 0.0
            h[m, a] = abs(h[m, a])
        elif y[m, a] > L:
            y[m, a] = L
            h[m, a] = -abs(h[m, a])


@numba.njit(cache=True, **_NO_NRT)
def _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy):  # type: ignore[no-untyped-def]
    wx = w[m, 0] - y[m, 0]
    wy = w[m, 1] - y[m, 1]
    dist = math.sqrt(wx * wx + wy * wy)
    if dist <= fp[P_WR] or w_age[m] >= ip[Q_WPERIOD]:
        w[m, 0] = _uniform(key_wx, m, t) * fp[P_L]
        w[m, 1] = _uniform(key_wy, m, t) * fp[P_L]
        w_age[m] = 0
        wx = w[m, 0] - y[m, 0]
        wy = w[m, 1] - y[m, 1]
        dist = math.sqrt(wx * wx + wy * wy)
    if dist > 0.0:
        ux = wx / dist
        uy = wy / dist
        if fp[P_TURN] >= 180.0 or h[m, 0] * ux + h[m, 1] * uy >= fp[P_COS]:
            h[m, 0] = ux
            h[m, 1] = uy
        else:
            hx = h[m, 0]
            hy = h[m, 1]
            sign = 1.0 if hx * uy - hy * ux >= 0.0 else -1.0
            h[m, 0] = hx * fp[P_COS] - sign * hy * fp[P_SIN]
            h[m, 1] = sign * hx * fp[P_SIN] + hy * fp[P_COS]
    y[m, 0] = y[m, 0] + fp[P_VO] * h[m, 0]
    y[m, 1] = y[m, 1] + fp[P_VO] * h[m, 1]


@numba.njit(cache=True, **_NO_NRT)
def _move_targets(X, Y, r, near, y, h, w, w_age, contacts, dash, cov, t, fp, ip, key_wx, key_wy):  # type: ignore[no-untyped-def]
    # near[m * LANES + r]: the agents within rho of target m before it moves;
    # the lane's own J targets (a block's runs may have fewer than its rows)
    n = X.shape[0] // LANES
    rho2 = fp[P_RHO] * fp[P_RHO]
    vo = fp[P_VO]
    d = ip[Q_D]
    for m in range(ip[Q_J]):
        n_near = near[m * LANES + r]
        cov[m] += 1 if n_near > 0 else 0
        straight = False
        if ip[Q_EVASIVE] == 0:
            _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy)
        elif dash[m] > 0:
            if ip[Q_COAST] == 1:
                _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy)
            else:
                straight = True
            dash[m] -= 1
            if dash[m] == 0:
                contacts[m] = 0
        elif n_near > 0:
            contacts[m] += 1
            sx = 0.0
            sy = 0.0
            for a in range(n):
                ex = X[a * LANES + r] - y[m, 0]
                ey = Y[a * LANES + r] - y[m, 1]
                if ex * ex + ey * ey <= rho2:
                    dx = y[m, 0] - X[a * LANES + r]
                    dy = y[m, 1] - Y[a * LANES + r]
                    wa = _pair_weight(math.sqrt(dx * dx + dy * dy), d)
                    sx = sx + wa * dx
                    sy = sy + wa * dy
            strength = _power(math.sqrt(math.pi / n_near), d)
            vx = strength * sx
            vy = strength * sy
            s = math.sqrt(vx * vx + vy * vy)
            if s == 0.0:
                straight = True
            else:
                h[m, 0] = vx / s
                h[m, 1] = vy / s
                if s > vo:
                    scale = vo / s
                    vx = vx * scale
                    vy = vy * scale
                y[m, 0] = y[m, 0] + vx
                y[m, 1] = y[m, 1] + vy
            if contacts[m] >= ip[Q_TLIMIT]:
                dash[m] = ip[Q_TEVADE]
                if ip[Q_TEVADE] == 0:
                    contacts[m] = 0
        elif ip[Q_COAST] == 1:
            contacts[m] = max(contacts[m] - 1, 0)
            straight = True
        else:
            contacts[m] = 0
            _waypoint_move(m, y, h, w, w_age, t, fp, ip, key_wx, key_wy)
        if straight:
            y[m, 0] = y[m, 0] + vo * h[m, 0]
            y[m, 1] = y[m, 1] + vo * h[m, 1]
        _reflect(y, h, m, fp[P_L])
        w_age[m] += 1


# ---------------------------------------------------------------------------
# The step, all lanes at once.


# The generator's uint64 constants as int64 bits (vector arithmetic is modulo 2**64 either way).
_GOLDEN_BITS = np.int64(rng.GOLDEN - 2**64)
_MUL1_BITS = np.int64(rng.MUL1 - 2**64)
_MUL2_BITS = np.int64(rng.MUL2 - 2**64)
_BIGGEST = np.int64(0x7FFFFFFFFFFFFFFF)


@numba.njit(cache=True, inline="always")
def _vmix64(z):  # type: ignore[no-untyped-def]
    z = (z ^ _lshr(z, 30)) * _splat(_MUL1_BITS)
    z = (z ^ _lshr(z, 27)) * _splat(_MUL2_BITS)
    return z ^ _lshr(z, 31)


@numba.njit(cache=True, inline="always")
def _vuniform(key, entity, counter):  # type: ignore[no-untyped-def]
    """_uniform lane by lane: key and entity int64 vectors (uint64 bits), counter >= 0."""
    golden = _splat(_GOLDEN_BITS)
    z = _vmix64(key ^ (entity * golden))
    z = _vmix64(z + _splat(np.int64(counter)) * golden)
    return _to_float(_lshr(z, 11)) * _splat(_TWO_M53)


@numba.njit(cache=True, inline="always")
def _vpower(base, e0, e1, e2, e3, e4, top):  # type: ignore[no-untyped-def]
    """base ** e lane by lane, with e's bits 0-4 as masks and top the
    highest bit any lane has: the products of engine._power, whose first
    product 1.0 * base is base; squarings past top are left out."""
    out = _sel(e0, base, _splat(1.0))
    if top >= 1:
        b = base * base
        out = _sel(e1, out * b, out)
        if top >= 2:
            b = b * b
            out = _sel(e2, out * b, out)
            if top >= 3:
                b = b * b
                out = _sel(e3, out * b, out)
                if top >= 4:
                    b = b * b
                    out = _sel(e4, out * b, out)
    return out


@intrinsic
def _lane_i(typingctx, v, r):  # type: ignore[no-untyped-def]
    """Lane r of an int64 vector."""

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.extract_element(args[0], builder.trunc(args[1], ir.IntType(32)))

    return signature(types.int64, v, r), codegen


@numba.njit(cache=True, **_NO_NRT)
def _fresh_sets(n, kk, mk):  # type: ignore[no-untyped-def]
    """Lane r's set of agent i: the first kk[r] other agents (a start that
    the exchanges of step 4 turn into the nearest; the sets keep their size)."""
    for r in range(LANES):
        for i in range(n):
            count = 0
            for j in range(n):
                member = j != i and count < kk[r]
                count += member
                mk[(i * n + j) * LANES + r] = -1 if member else 0


@numba.njit(cache=True, inline="always")
def _d2_bits(X, Y, j, xi, yi):  # type: ignore[no-untyped-def]
    # the squared distance of agent j from (xi, yi) as the all-pairs pass computes it
    dx = _ld(X, j * LANES) - xi
    dy = _ld(Y, j * LANES) - yi
    return _bits(dx * dx + dy * dy)


@numba.njit(cache=True, **_NO_NRT)
def _fix_row(i, n, X, Y, mk, far, near):  # type: ignore[no-untyped-def]
    """Agent i's set in every lane, its mask row in mk, given the bits of its
    members' largest squared distance (far) and of the others' smallest (near).

    A lane's set is the reference's (the kk first by squared distance, then
    id) when its farthest member (ties: the highest id) comes before its
    nearest other agent (ties: the lowest id); while it does not, the two
    change places. A pass finds both, and what far and near are after the
    exchange (the second largest member and second smallest other), so
    that one pass settles the usual change of one newcomer.
    """
    big = _splat(_BIGGEST)
    minus = _splat(np.int64(-1))
    zero = _splat(np.int64(0))
    one = _splat(np.int64(1))
    xi = _ld(X, i * LANES)
    yi = _ld(Y, i * LANES)
    row = i * n * LANES
    while not _all(far < near):
        far_j = minus  # the highest id at far among the members
        near_j = big  # the lowest id at near among the others
        at_far = zero
        at_near = zero
        below = minus  # the members' largest below far
        above = big  # the others' smallest above near
        for j in range(n):
            if j == i:
                continue
            b = _d2_bits(X, Y, j, xi, yi)
            m = _ldm(mk, row + j * LANES)
            jv = _splat(np.int64(j))
            f = m & (b == far)
            far_j = _vmax(far_j, _sel(f, jv, minus))
            at_far = at_far + _sel(f, one, zero)
            below = _vmax(below, _sel(m & (b < far), b, minus))
            e = ~m & (b == near)
            near_j = _vmin(near_j, _sel(e, jv, big))
            at_near = at_near + _sel(e, one, zero)
            above = _vmin(above, _sel(~m & (b > near), b, big))
        ok = (far < near) | ((far == near) & (far_j < near_j))
        if _all(ok):
            return
        for r in range(LANES):
            if not _lane(ok, r):
                mk[row + _lane_i(far_j, r) * LANES + r] = 0
                mk[row + _lane_i(near_j, r) * LANES + r] = -1
        far2 = _sel(at_far > one, far, below)
        near2 = _sel(at_near > one, near, above)
        new_far = _vmax(far2, near)
        new_near = _vmin(near2, far)
        # settled lanes pass every later check; a lane whose new far equals
        # its new near settles the tie by ids in the next pass
        far = _sel(ok, minus, new_far)
        near = _sel(ok, big, new_near)


@numba.njit(cache=True, inline="always")
def _take(m, b, jv, f1, f2, fj, n1, n2, nj):  # type: ignore[no-untyped-def]
    """A row's extremes with one more agent, of a higher id than all before
    it: squared-distance bits b, id jv, a member where m. The two largest
    (smallest) of a multiset are kept as max(second, min(first, b))."""
    fj = _sel(m & (b >= f1), jv, fj)
    f2 = _sel(m, _vmax(f2, _vmin(f1, b)), f2)
    f1 = _sel(m, _vmax(f1, b), f1)
    nj = _sel(~m & (b < n1), jv, nj)
    n2 = _sel(m, n2, _vmin(n2, _vmax(n1, b)))
    n1 = _sel(m, n1, _vmin(n1, b))
    return f1, f2, fj, n1, n2, nj


@numba.njit(cache=True, inline="always")
def _load6(F1, F2, FJ, N1, N2, NJ, f):  # type: ignore[no-untyped-def]
    return _ld(F1, f), _ld(F2, f), _ld(FJ, f), _ld(N1, f), _ld(N2, f), _ld(NJ, f)


@numba.njit(cache=True, inline="always")
def _store6(F1, F2, FJ, N1, N2, NJ, f, f1, f2, fj, n1, n2, nj):  # type: ignore[no-untyped-def]
    _st(F1, f, f1)
    _st(F2, f, f2)
    _st(FJ, f, fj)
    _st(N1, f, n1)
    _st(N2, f, n2)
    _st(NJ, f, nj)


@numba.njit(cache=True, inline="always")
def _settle(i, n, X, Y, mk, f1, f2, fj, n1, n2, nj):  # type: ignore[no-untyped-def]
    """Agent i's set, all its pairs seen: it stands in a lane where its
    farthest member comes before its nearest other agent; elsewhere the two
    change places, and what they were next tells whether that settles it
    (one newcomer, the usual change) or _fix_row must go on."""
    ok = (f1 < n1) | ((f1 == n1) & (fj < nj))
    if _all(ok):
        return
    row = i * n * LANES
    for r in range(LANES):
        if not _lane(ok, r):
            mk[row + _lane_i(fj, r) * LANES + r] = 0
            mk[row + _lane_i(nj, r) * LANES + r] = -1
    # after the exchange: settled lanes pass _fix_row's check
    far = _sel(ok, _splat(np.int64(-1)), _vmax(f2, n1))
    near = _sel(ok, _splat(_BIGGEST), _vmin(n2, f1))
    if not _all(far < near):
        _fix_row(i, n, X, Y, mk, far, near)


@numba.njit(cache=True, **_NO_NRT)
def _neighbours(n, X, Y, mk, F1, F2, FJ, N1, N2, NJ):  # type: ignore[no-untyped-def]
    """Step 4 over the pairs i < j: the bits of each squared distance once, as
    the engine's all-pairs pass computes it, for both ends. Each agent keeps,
    per lane, its farthest member (F1, of the farthest the highest id FJ)
    and the next (F2), its nearest other agent (N1, the lowest id NJ) and
    the next (N2): the other ends of an agent's pairs come in ascending id.
    A row is settled (_settle) once its pairs are seen, since later pairs do
    not read it; any set stands or is settled, so the start of a run
    (_fresh_sets) needs nothing else.

    Rows go two at a time (i and a = i + 1), so that each later agent j's
    extremes are loaded and stored once for both.
    """
    big = _splat(_BIGGEST)
    minus = _splat(np.int64(-1))
    for i in range(n):
        f = i * LANES
        _st(F1, f, minus)
        _st(F2, f, minus)
        _st(N1, f, big)
        _st(N2, f, big)
    for i in range(0, n, 2):
        f = i * LANES
        if i + 1 == n:  # the last row alone: all its pairs are seen
            f1, f2, fj, n1, n2, nj = _load6(F1, F2, FJ, N1, N2, NJ, f)
            _settle(i, n, X, Y, mk, f1, f2, fj, n1, n2, nj)
            continue
        a = i + 1
        fa = a * LANES
        xi = _ld(X, f)
        yi = _ld(Y, f)
        xa = _ld(X, fa)
        ya = _ld(Y, fa)
        iv = _splat(np.int64(i))
        av = _splat(np.int64(a))
        f1, f2, fj, n1, n2, nj = _load6(F1, F2, FJ, N1, N2, NJ, f)
        g1, g2, gj, m1, m2, mj = _load6(F1, F2, FJ, N1, N2, NJ, fa)
        b = _d2_bits(X, Y, a, xi, yi)
        f1, f2, fj, n1, n2, nj = _take(_ldm(mk, (i * n + a) * LANES), b, av, f1, f2, fj, n1, n2, nj)
        g1, g2, gj, m1, m2, mj = _take(_ldm(mk, (a * n + i) * LANES), b, iv, g1, g2, gj, m1, m2, mj)
        for j in range(a + 1, n):
            jv = _splat(np.int64(j))
            bi = _d2_bits(X, Y, j, xi, yi)
            ba = _d2_bits(X, Y, j, xa, ya)
            f1, f2, fj, n1, n2, nj = _take(_ldm(mk, (i * n + j) * LANES), bi, jv, f1, f2, fj, n1, n2, nj)
            g1, g2, gj, m1, m2, mj = _take(_ldm(mk, (a * n + j) * LANES), ba, jv, g1, g2, gj, m1, m2, mj)
            # j's row: i, then a, higher ids than j's earlier pairs
            g = j * LANES
            o1, o2, oj, p1, p2, pj = _load6(F1, F2, FJ, N1, N2, NJ, g)
            o1, o2, oj, p1, p2, pj = _take(_ldm(mk, (j * n + i) * LANES), bi, iv, o1, o2, oj, p1, p2, pj)
            o1, o2, oj, p1, p2, pj = _take(_ldm(mk, (j * n + a) * LANES), ba, av, o1, o2, oj, p1, p2, pj)
            _store6(F1, F2, FJ, N1, N2, NJ, g, o1, o2, oj, p1, p2, pj)
        _settle(i, n, X, Y, mk, f1, f2, fj, n1, n2, nj)
        _settle(a, n, X, Y, mk, g1, g2, gj, m1, m2, mj)


@numba.njit(cache=True, **_NO_NRT)
def _repulsion(n, X, Y, mk, VT, SX, SY, NW, ND, NB, wbits, wtop):  # type: ignore[no-untyped-def]
    """Steps 7 and 5 over the pairs i < j that are some lane's neighbours:
    the pair's term w(r) (x_i - x_j) once, with engine._weigh's operations;
    added to i's sums where j is i's neighbour and subtracted from j's where
    i is j's (j's term is exactly its negation), and each end's newest
    neighbour stamp and nearest holder of it (ties: the lower id) updated.

    An agent's nearest holder of NONE (no stamp) is never read, so a pair
    whose one end holds none in any lane leaves the other's alone.

    Each agent's sums and holders run over its neighbours in ascending id
    (the pairs (j, i), j < i, come before (i, j)), the reference's order;
    a lane where the pair are not neighbours adds +0.0 (subtracts 0.0),
    which leaves a sum from +0.0 as it is.
    """
    zero = _splat(0.0)
    none = _splat(np.int64(NONE))
    one = _splat(1.0)
    floor = _splat(R_FLOOR)
    e0 = _ldm(wbits, 0)
    e1 = _ldm(wbits, LANES)
    e2 = _ldm(wbits, 2 * LANES)
    e3 = _ldm(wbits, 3 * LANES)
    e4 = _ldm(wbits, 4 * LANES)
    inf = _splat(np.inf)
    zero_i = _splat(np.int64(0))
    for i in range(n):
        f = i * LANES
        _st(SX, f, zero)
        _st(SY, f, zero)
        _st(NW, f, none)
        _st(ND, f, inf)
        _st(NB, f, zero_i)
    for i in range(n):
        f = i * LANES
        xi = _ld(X, f)
        yi = _ld(Y, f)
        vi = _ld(VT, f)
        # i offers no stamp in any lane: its pairs leave the others' newest
        # as it is, and their nearest holder is read only past a stamp
        holds = _any(vi != none)
        iv = _splat(np.int64(i))
        ax = _ld(SX, f)
        ay = _ld(SY, f)
        newest = _ld(NW, f)
        near = _ld(ND, f)
        best = _ld(NB, f)
        for j in range(i + 1, n):
            mij = _ldm(mk, (i * n + j) * LANES)
            mji = _ldm(mk, (j * n + i) * LANES)
            if not _any(mij | mji):
                continue
            g = j * LANES
            xj = _ld(X, g)
            yj = _ld(Y, g)
            dx = xj - xi
            dy = yj - yi
            d2 = dx * dx + dy * dy
            r = _sqrt(d2)
            w = _vpower(one / _sel(r > floor, r, floor), e0, e1, e2, e3, e4, wtop)
            tx = w * (xi - xj)
            ty = w * (yi - yj)
            # i's neighbour j
            ax = ax + _sel(mij, tx, zero)
            ay = ay + _sel(mij, ty, zero)
            vt = _sel(mij, _ld(VT, g), none)
            newer = vt > newest
            take = newer | (mij & (vt == newest) & (d2 < near))
            newest = _sel(newer, vt, newest)
            near = _sel(take, d2, near)
            best = _sel(take, _splat(np.int64(j)), best)
            # j's neighbour i
            _st(SX, g, _ld(SX, g) - _sel(mji, tx, zero))
            _st(SY, g, _ld(SY, g) - _sel(mji, ty, zero))
            if holds:
                vt = _sel(mji, vi, none)
                other_newest = _ld(NW, g)
                other_near = _ld(ND, g)
                newer = vt > other_newest
                take = newer | (mji & (vt == other_newest) & (d2 < other_near))
                _st(NW, g, _sel(newer, vt, other_newest))
                _st(ND, g, _sel(take, d2, other_near))
                _st(NB, g, _sel(take, iv, _ld(NB, g)))
        _st(SX, f, ax)
        _st(SY, f, ay)
        _st(NW, f, newest)
        _st(ND, f, near)
        _st(NB, f, best)


@numba.njit(cache=True, **_NO_NRT)
def _run_block(  # type: ignore[no-untyped-def]
    ids, X, Y, VX, VY, AR, PSX, PSY, TS, PAX, PAY, TA, TRK,
    ty, th, tw, twa, tct, tds, cov, eng,
    t0, n_steps, kk, everyone, fv, iv, fp, ip, wbits, sbits, wtop, stop, keys,
    mk, F1, F2, FJ, N1, N2, NJ, SPX, SPY, ST, VT, SX, SY, BT, ND, BJ, TGX, TGY, NEAR_T, lanes,
    trace_x, trace_y, trace_s, trace_nbr,
):  # fmt: skip
    """n_steps steps of LANES runs. Agent arrays (N, LANES), targets
    (LANES, J, ...), parameters: fv, iv (value, LANES) rows, fp, ip (LANES,
    value) rows for the scalar target code; wbits, sbits: the bits of d + 1
    and d as masks (_POWER_BITS, LANES); keys (3, LANES) the random stream
    keys (agent r, waypoint x, waypoint y) as int64 bits."""
    L = LANES
    n = X.shape[0] // L
    J = ty.shape[1]
    rho = _ld(fv, P_RHO * L)
    rho2 = rho * rho
    margin = rho / _splat(2.0)
    hi_wall = _ld(fv, P_L * L) - margin
    memory = _ld(iv, Q_M * L)
    relay = _ld(iv, Q_RELAY * L) != _splat(np.int64(0))
    normalise = _ld(iv, Q_NORMALISE * L) != _splat(np.int64(0))
    bounded = _ld(iv, Q_BOUNDED * L) != _splat(np.int64(0))
    va = _ld(fv, P_VA * L)
    omega = _ld(fv, P_OMEGA * L)
    c = _ld(fv, P_C * L)
    armin = _ld(fv, P_ARMIN * L)
    armax = _ld(fv, P_ARMAX * L)
    dtrack = _ld(fv, P_DTRACK * L)
    dexplore = _ld(fv, P_DEXPLORE * L)
    alpha_k = _ld(fv, P_ALPHA_K * L)
    key_r = _ld(keys, 0)
    none = _splat(np.int64(NONE))
    zero_i = _splat(np.int64(0))
    one_i = _splat(np.int64(1))
    zero = _splat(0.0)
    one = _splat(1.0)
    engaged = _ld(eng, 0)
    lane = _ld(lanes, 0)
    s0 = _ldm(sbits, 0)
    s1 = _ldm(sbits, L)
    s2 = _ldm(sbits, 2 * L)
    s3 = _ldm(sbits, 3 * L)
    s4 = _ldm(sbits, 4 * L)
    record = trace_x.shape[1] > 0
    record_nbr = trace_nbr.shape[1] > 0
    _fresh_sets(n, kk, mk)
    for step in range(n_steps):
        t = t0 + step
        tv = _splat(np.int64(t))
        # 1. targets: the agents near each, all lanes at once; then run by run
        for m in range(J):
            for r in range(L):
                TGX[m * L + r] = ty[r, m, 0]
                TGY[m * L + r] = ty[r, m, 1]
            gx = _ld(TGX, m * L)
            gy = _ld(TGY, m * L)
            count = zero_i
            for a in range(n):
                dx = _ld(X, a * L) - gx
                dy = _ld(Y, a * L) - gy
                count = count + _sel(dx * dx + dy * dy <= rho2, one_i, zero_i)
            _st(NEAR_T, m * L, count)
        for r in range(L):
            _move_targets(X, Y, r, NEAR_T, ty[r], th[r], tw[r], twa[r], tct[r], tds[r], cov[r], t,
                          fp[r], ip[r], np.uint64(keys[L + r]), np.uint64(keys[2 * L + r]))  # fmt: skip
        for m in range(J):
            for r in range(L):
                TGX[m * L + r] = ty[r, m, 0]
                TGY[m * L + r] = ty[r, m, 1]
        # 2. engagement as left by step t-1
        for i in range(n):
            engaged = engaged + _sel(_ldm(TRK, i * L), one_i, zero_i)
        # 3. own sightings; then the snapshot each agent offers
        for i in range(n):
            f = i * L
            xi = _ld(X, f)
            yi = _ld(Y, f)
            ts = _ld(TS, f)
            ts = _sel(tv <= ts + memory, ts, none)
            if J > 0:
                bx = _ld(TGX, 0)
                by = _ld(TGY, 0)
                dx = bx - xi
                dy = by - yi
                best = dx * dx + dy * dy
                for m in range(1, J):
                    gx = _ld(TGX, m * L)
                    gy = _ld(TGY, m * L)
                    dx = gx - xi
                    dy = gy - yi
                    md2 = dx * dx + dy * dy
                    nearer = md2 < best
                    best = _sel(nearer, md2, best)
                    bx = _sel(nearer, gx, bx)
                    by = _sel(nearer, gy, by)
                seen = best <= rho2
                _st(PSX, f, _sel(seen, bx, _ld(PSX, f)))
                _st(PSY, f, _sel(seen, by, _ld(PSY, f)))
                ts = _sel(seen, tv, ts)
            _st(TS, f, ts)
            ta = _ld(TA, f)
            att = relay & (tv <= ta + memory) & (ta > ts)
            _st(SPX, f, _sel(att, _ld(PAX, f), _ld(PSX, f)))
            _st(SPY, f, _sel(att, _ld(PAY, f), _ld(PSY, f)))
            _st(ST, f, _sel(att, ta, ts))
        # 4. neighbours (with k = N - 1 in every lane everyone's, once found)
        if step == 0 or not everyone:
            _neighbours(n, X, Y, mk, F1, F2, FJ, N1, N2, NJ)
        if record_nbr:
            for r in range(L):
                for i in range(n):
                    q = 0
                    for j in range(n):
                        if mk[(i * n + j) * L + r] != 0:
                            trace_nbr[r, step, i, q] = j
                            q += 1
        # 5. the valid stamps; 7. the repulsion sums with step 5's newest
        for j in range(n):
            sj = _ld(ST, j * L)
            _st(VT, j * L, _sel(tv <= sj + memory, sj, none))
        _repulsion(n, X, Y, mk, VT, SX, SY, BT, ND, BJ, wbits, wtop)
        # 5-8. every agent decides from the snapshot
        for i in range(n):
            f = i * L
            xi = _ld(X, f)
            yi = _ld(Y, f)
            own = _ld(VT, f)
            newest = _ld(BT, f)
            adopt = newest > own
            pax = _ld(SPX, f)
            pay = _ld(SPY, f)
            if _any(adopt):  # the holder's offer, lane by lane
                at = _ld(BJ, f) * _splat(np.int64(L)) + lane
                pax = _sel(adopt, _gather(SPX, at), pax)
                pay = _sel(adopt, _gather(SPY, at), pay)
                _st(TS, f, _sel(adopt, none, _ld(TS, f)))
            stamp = _sel(adopt, newest, own)
            _st(PAX, f, pax)
            _st(PAY, f, pay)
            _st(TA, f, stamp)
            tracking = stamp != none
            _stm(TRK, f, tracking)
            # 6. social-only PSO attraction
            cr = c * _vuniform(key_r, _ld(ids, f), t)
            vx = omega * _ld(VX, f)
            vy = omega * _ld(VY, f)
            vx = _sel(tracking, vx + cr * (pax - xi), vx)
            vy = _sel(tracking, vy + cr * (pay - yi), vy)
            # 7. adaptive repulsion
            ar = _ld(AR, f)
            down = ar - dtrack
            down = _sel(bounded, _vmax(down, armin), down)
            up = ar + dexplore
            up = _sel(bounded, _vmin(up, armax), up)
            ar = _sel(tracking & (ar > armin), down, _sel(~tracking & (ar < armax), up, ar))
            _st(AR, f, ar)
            strength = _vpower(ar * alpha_k, s0, s1, s2, s3, s4, stop)
            vx = vx + strength * _ld(SX, f)
            vy = vy + strength * _ld(SY, f)
            # step 8
            s = _sqrt(vx * vx + vy * vy)
            limit = (normalise & (s > zero)) | (~normalise & (s > va))
            scale = _sel(limit, va / s, one)
            _st(VX, f, vx * scale)
            _st(VY, f, vy * scale)
        # 9. move and clamp
        for i in range(n):
            f = i * L
            _st(X, f, _vmin(_vmax(_ld(X, f) + _ld(VX, f), margin), hi_wall))
            _st(Y, f, _vmin(_vmax(_ld(Y, f) + _ld(VY, f), margin), hi_wall))
        if record:
            for r in range(L):
                for i in range(n):
                    trace_x[r, step, i, 0] = X[i * L + r]
                    trace_x[r, step, i, 1] = Y[i * L + r]
                    trace_s[r, step, i] = TRK[i * L + r] != 0
                for m in range(J):
                    trace_y[r, step, m, 0] = ty[r, m, 0]
                    trace_y[r, step, m, 1] = ty[r, m, 1]
    _st(eng, 0, engaged)


# ---------------------------------------------------------------------------
# Python side: runs in, blocks of LANES out.


def group(params: Params) -> tuple[int]:
    """What the runs of one block share: N (k, J and the rest are each run's own)."""
    return (params.n_agents,)


def fits(params: Params) -> bool:
    """Whether a run can be one lane of a block: the paper's strategy (the
    only one compiled) with the step and target the block compiles
    (`update = sync`, no evasive target on waypoints before its first
    contact: those run alone, in `engine.run`), N up to MAX_AGENTS."""
    return refusal(params) is None


def refusal(params: Params) -> str | None:
    """Why a run cannot be a lane of a block (None: it can)."""
    if params.strategy != "paper":
        return f"strategy={params.strategy!r} is not compiled: a block runs the paper's only"
    if params.update != "sync":
        return f"update={params.update!r} is not compiled: a block runs update = sync only"
    if params.policy == "evasive" and params.evasive_start != "coast":
        return (
            f"evasive_start={params.evasive_start!r} is not compiled: a block runs evasive_start = coast only"
        )
    if not 1 <= params.n_agents <= MAX_AGENTS:
        return f"n_agents={params.n_agents} is not allowed in a block: 1 to {MAX_AGENTS}"
    return None


def pays(params: Params) -> bool:
    """Whether a run is quicker as a lane of a full block than alone."""
    return fits(params) and params.n_agents <= PAYS_UP_TO_N


def fewest(n_agents: int) -> int:
    """The fewest runs of N agents for which a block pays."""
    return MIN_RUNS if n_agents <= SHORT_BLOCKS_UP_TO_N else LANES


def run(
    worlds: Sequence[World],
    params: Sequence[Params],
    steps: int,
    record: bool = False,
    neighbours: bool = False,
) -> list[EngineResult]:
    """Advance each world by `steps` steps under its own parameters, LANES
    at a time; each result is bit for bit `engine.run(world, params, steps)`'s.

    The runs must share N and the start step, and have N <= MAX_AGENTS; the
    callers' arrays are not touched. record and neighbours as in
    engine.run.
    """
    if len(worlds) != len(params):
        raise ValueError(f"{len(worlds)} worlds but {len(params)} parameter sets: one of each per run")
    if not worlds:
        return []
    if steps < 0:
        raise ValueError(f"steps={steps} is not allowed: >= 0")
    first = group(params[0])
    for w, p in zip(worlds, params, strict=True):
        why = refusal(p)
        if why is not None:
            raise ValueError(why)
        if group(p) != first:
            raise ValueError(f"runs of one call share N: n_agents={p.n_agents} and {params[0].n_agents}")
        if w.t != worlds[0].t:
            raise ValueError(f"runs of one call start at one step: t = {w.t} and {worlds[0].t}")
        if w.agents.x.shape[0] != p.n_agents or w.targets.y.shape[0] != p.n_targets:
            raise ValueError(
                f"a world of {w.agents.x.shape[0]} agents and {w.targets.y.shape[0]} targets "
                f"does not match n_agents={p.n_agents}, n_targets={p.n_targets}"
            )
    out: list[EngineResult] = []
    for start in range(0, len(worlds), LANES):
        real = list(range(start, min(start + LANES, len(worlds))))
        lanes = real + [real[-1]] * (LANES - len(real))  # a short block repeats its last run
        res = _block([worlds[i] for i in lanes], [params[i] for i in lanes], steps, record, neighbours)
        out.extend(res[: len(real)])
    return out


# A vector is 64 bytes: arrays start on a cache line, so that no vector
# straddles two (numpy aligns to 16 bytes).
_ALIGN = 64


def _aligned(shape: int | tuple[int, ...], dtype: Any, fill: Any = None) -> np.ndarray:
    """An uninitialised (or filled) C-contiguous array whose data starts on a cache line."""
    dt = np.dtype(dtype)
    count = int(np.prod(shape))
    raw = np.empty(count * dt.itemsize + _ALIGN, dtype=np.uint8)
    skip = -raw.ctypes.data % _ALIGN
    out = raw[skip : skip + count * dt.itemsize].view(dt).reshape(shape)
    if fill is not None:
        out[...] = fill
    return out


def _lanes(arrays: Sequence[np.ndarray], dtype: Any) -> np.ndarray:
    """Per-run arrays (n,) stacked as (n, LANES), run index innermost."""
    out = _aligned((len(arrays[0]), LANES), dtype)
    out[...] = np.stack(arrays, axis=-1)
    return out


def _rows(arrays: Sequence[np.ndarray], rows: int, fill: Any) -> np.ndarray:
    """Per-run arrays (J_r, ...) as one (LANES, rows, ...) array, each run's
    missing rows filled."""
    first = arrays[0]
    out = np.full((len(arrays), rows, *first.shape[1:]), fill, dtype=first.dtype)
    for r, a in enumerate(arrays):
        out[r, : len(a)] = a
    return out


def _bit_masks(exponents: Sequence[int]) -> np.ndarray:
    """(_POWER_BITS, LANES) int8: -1 where bit q of lane r's exponent is set."""
    e = np.array(exponents, dtype=np.int64)
    return np.ascontiguousarray(-((e[None, :] >> np.arange(_POWER_BITS)[:, None]) & 1), dtype=np.int8)


def _top(exponents: Sequence[int]) -> int:
    """The highest bit of any of the exponents (0 for none)."""
    return max(max(exponents).bit_length() - 1, 0)


def _block(
    worlds: Sequence[World], params: Sequence[Params], steps: int, record: bool, neighbours: bool
) -> list[EngineResult]:
    L = LANES
    n = params[0].n_agents
    kks = [min(p.k, n - 1) for p in params]
    Js = [p.n_targets for p in params]
    J = max(Js)
    ag = [w.agents for w in worlds]
    tg = [w.targets for w in worlds]
    for p in params:
        if p.d + 1 >= 1 << _POWER_BITS:
            raise ValueError(f"d={p.d} is not allowed here: d + 1 below {1 << _POWER_BITS}")
    ids = _lanes([a.ids for a in ag], np.int64)
    X = _lanes([a.x[:, 0] for a in ag], np.float64)
    Y = _lanes([a.x[:, 1] for a in ag], np.float64)
    VX = _lanes([a.v[:, 0] for a in ag], np.float64)
    VY = _lanes([a.v[:, 1] for a in ag], np.float64)
    AR = _lanes([a.a_r for a in ag], np.float64)
    PSX = _lanes([a.p_self[:, 0] for a in ag], np.float64)
    PSY = _lanes([a.p_self[:, 1] for a in ag], np.float64)
    TS = _lanes([a.t_self for a in ag], np.int64)
    PAX = _lanes([a.p_att[:, 0] for a in ag], np.float64)
    PAY = _lanes([a.p_att[:, 1] for a in ag], np.float64)
    TA = _lanes([a.t_att for a in ag], np.int64)
    TRK = _lanes([-a.tracking.astype(np.int8) for a in ag], np.int8)
    # J rows of targets in every lane: a run with fewer has its rest at
    # infinity, where no agent sees them, and its target code leaves them
    ty = _rows([t.y for t in tg], J, np.inf)
    th = _rows([t.heading for t in tg], J, 0.0)
    tw = _rows([t.waypoint for t in tg], J, 0.0)
    twa = _rows([t.waypoint_age for t in tg], J, 0)
    tct = _rows([t.contacts for t in tg], J, 0)
    tds = _rows([t.dash for t in tg], J, 0)
    cov = np.zeros((L, J), dtype=np.int64)
    eng = _aligned(L, np.int64, 0)
    packed = [_pack(p) for p in params]
    fp = np.array([f for f, _ in packed], dtype=np.float64)
    ip = np.array([i for _, i in packed], dtype=np.int64)
    fv = _aligned(fp.T.shape, np.float64, fp.T)
    iv = _aligned(ip.T.shape, np.int64, ip.T)
    wbits = _bit_masks([p.d + 1 for p in params])
    sbits = _bit_masks([p.d for p in params])
    keys = np.array(
        [
            [rng.stream_key(p.seed, purpose) for p in params]
            for purpose in (rng.AGENT_R, rng.WAYPOINT_X, rng.WAYPOINT_Y)
        ],
        dtype=np.uint64,
    ).view(np.int64)
    mk = _aligned(n * n * L, np.int8, 0)
    SPX, SPY, SX, SY, ND = (_aligned(n * L, np.float64) for _ in range(5))
    ST, VT, BT, BJ, F1, F2, FJ, N1, N2, NJ = (_aligned(n * L, np.int64) for _ in range(10))
    TGX, TGY = _aligned(J * L, np.float64), _aligned(J * L, np.float64)
    NEAR_T = _aligned(J * L, np.int64)
    rec = steps if record else 0
    trace_x = np.zeros((L, rec, n, 2))
    trace_y = np.zeros((L, rec, J, 2))
    trace_s = np.zeros((L, rec, n), dtype=np.bool_)
    trace_nbr = np.full((L, rec if neighbours else 0, n, max(kks)), -1, dtype=np.int64)
    t0 = worlds[0].t
    _run_block(
        ids.ravel(), X.ravel(), Y.ravel(), VX.ravel(), VY.ravel(), AR.ravel(), PSX.ravel(), PSY.ravel(),
        TS.ravel(), PAX.ravel(), PAY.ravel(), TA.ravel(), TRK.ravel(),
        ty, th, tw, twa, tct, tds, cov, eng,
        t0, steps, np.array(kks, dtype=np.int64), all(kk == n - 1 for kk in kks),
        fv.ravel(), iv.ravel(), fp, ip, wbits.ravel(), sbits.ravel(),
        _top([p.d + 1 for p in params]), _top([p.d for p in params]), keys.ravel(),
        mk, F1, F2, FJ, N1, N2, NJ, SPX, SPY, ST, VT, SX, SY, BT, ND, BJ, TGX, TGY, NEAR_T, np.arange(L),
        trace_x, trace_y, trace_s, trace_nbr,
    )  # fmt: skip
    results = []
    for r in range(L):
        agents = Agents(
            ids=ids[:, r].copy(),
            x=np.stack([X[:, r], Y[:, r]], axis=1),
            v=np.stack([VX[:, r], VY[:, r]], axis=1),
            a_r=AR[:, r].copy(),
            p_self=np.stack([PSX[:, r], PSY[:, r]], axis=1),
            t_self=TS[:, r].copy(),
            p_att=np.stack([PAX[:, r], PAY[:, r]], axis=1),
            t_att=TA[:, r].copy(),
            tracking=TRK[:, r] != 0,
        )
        j = Js[r]
        targets = Targets(
            y=ty[r, :j].copy(),
            heading=th[r, :j].copy(),
            waypoint=tw[r, :j].copy(),
            waypoint_age=twa[r, :j].copy(),
            contacts=tct[r, :j].copy(),
            dash=tds[r, :j].copy(),
        )
        trace = None
        if record:
            nbr = trace_nbr[r, :, :, : kks[r]] if neighbours else None
            trace = Trace(x=trace_x[r], tracking=trace_s[r], y=trace_y[r, :, :j], neighbours=nbr)
        results.append(
            EngineResult(
                world=World(t=t0 + steps, agents=agents, targets=targets),
                covered=int(cov[r, :j].sum()),
                engaged=int(eng[r]),
                trace=trace,
            )
        )
    return results
