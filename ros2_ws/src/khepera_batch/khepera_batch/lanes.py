"""Lane vectors: LANES float64 values, one per robot of a lock-step group (episodes.py),
as explicit LLVM vectors.

numba compiles with LLVM's loop vectoriser only (its SLP vectoriser is off by default,
NUMBA_SLP_VECTORIZE=0), so a loop over the 8 lanes of a group, being short and of
constant length, is unrolled into scalar code; with a runtime lane count it vectorises
but keeps its sums in memory (the arrays may alias), a load and a store per term. These
two intrinsics hold a row's 8 sums in one vector register instead. Each lane is summed
exactly as the scalar loop `s = 0.0; for p: s += w[p] * x[p]` sums it: the terms in
order, a multiply then an add (no fused multiply-add, as numba emits none without
fastmath), so the numbers are those of one robot computed alone (doc/batch_engine.md).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

LANES = 8  # robots stepped in lock-step by one thread


def _vec_ptr(builder, data, offset, vty):
    return builder.bitcast(builder.gep(data, [offset]), vty.as_pointer())


def _splat(builder, value, vty):
    v = builder.insert_element(ir.Constant(vty, ir.Undefined), value, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(
        v, ir.Constant(vty, ir.Undefined), ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES)
    )


def _sum_loop(builder, start, stop, init, term):
    """acc = init; for p in range(start, stop): acc = acc + term(p) (vectors); -> acc."""
    i64 = ir.IntType(64)
    pre = builder.block
    head = builder.append_basic_block("lanes.head")
    body = builder.append_basic_block("lanes.body")
    done = builder.append_basic_block("lanes.done")
    builder.branch(head)
    with builder.goto_block(head):
        p = builder.phi(i64)
        acc = builder.phi(init.type)
        p.add_incoming(start, pre)
        acc.add_incoming(init, pre)
        builder.cbranch(builder.icmp_signed("<", p, stop), body, done)
    with builder.goto_block(body):
        new = builder.fadd(acc, term(p))
        p.add_incoming(builder.add(p, ir.Constant(i64, 1)), builder.block)
        acc.add_incoming(new, builder.block)
        builder.branch(head)
    builder.position_at_end(done)
    return acc


def _ints(context, builder, sig, args, positions):
    return [context.cast(builder, args[k], sig.args[k], types.int64) for k in positions]


@intrinsic
def csr_rows(typingctx, out, oo, val, idx, lo, hi, S):
    """out[oo + l] = sum over p in [lo, hi) of val[p] * S[idx[p] * LANES + l], l < LANES
    (a CSR row times LANES lane-major vectors). Arrays C-contiguous float64 (idx int64);
    no bounds checks: the callers' indices are in range by construction."""
    sig = types.void(out, oo, val, idx, lo, hi, S)

    def codegen(context, builder, signature, args):
        a_out, a_val, a_idx, a_s = (
            context.make_array(signature.args[k])(context, builder, args[k]) for k in (0, 2, 3, 6)
        )
        oo_v, lo_v, hi_v = _ints(context, builder, signature, args, (1, 4, 5))
        vty = ir.VectorType(ir.DoubleType(), LANES)

        def term(p):
            w = builder.load(builder.gep(a_val.data, [p]))
            j = builder.mul(builder.load(builder.gep(a_idx.data, [p])), ir.Constant(ir.IntType(64), LANES))
            return builder.fmul(_splat(builder, w, vty), builder.load(_vec_ptr(builder, a_s.data, j, vty), align=8))

        acc = _sum_loop(builder, lo_v, hi_v, ir.Constant(vty, [0.0] * LANES), term)
        builder.store(acc, _vec_ptr(builder, a_out.data, oo_v, vty), align=8)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def dense_row(typingctx, out, oo, coef, c0, n, S, s0, accumulate):
    """out[oo + l] (accumulate: +=, else =) sum over i < n of coef.flat[c0 + i] *
    S[s0 + i * LANES + l], l < LANES (a dense row, e.g. a readout, on lane vectors)."""
    sig = types.void(out, oo, coef, c0, n, S, s0, accumulate)

    def codegen(context, builder, signature, args):
        a_out, a_coef, a_s = (context.make_array(signature.args[k])(context, builder, args[k]) for k in (0, 2, 5))
        oo_v, c0_v, n_v, s0_v = _ints(context, builder, signature, args, (1, 3, 4, 6))
        vty = ir.VectorType(ir.DoubleType(), LANES)
        optr = _vec_ptr(builder, a_out.data, oo_v, vty)
        init = builder.select(args[7], builder.load(optr, align=8), ir.Constant(vty, [0.0] * LANES))

        def term(i):
            w = builder.load(builder.gep(a_coef.data, [builder.add(c0_v, i)]))
            xo = builder.add(s0_v, builder.mul(i, ir.Constant(ir.IntType(64), LANES)))
            return builder.fmul(_splat(builder, w, vty), builder.load(_vec_ptr(builder, a_s.data, xo, vty), align=8))

        builder.store(_sum_loop(builder, ir.Constant(ir.IntType(64), 0), n_v, init, term), optr, align=8)
        return context.get_dummy_value()

    return sig, codegen


def _vec_call(builder, name, args, vty):
    """LLVM intrinsic `name` (llvm.fabs, llvm.floor, llvm.copysign) on a vector of doubles."""
    fnty = ir.FunctionType(vty, [vty] * len(args))
    return builder.call(cgutils.get_or_insert_function(builder.module, fnty, f"{name}.v{vty.count}f64"), args)


# 2^52 as a double: k + 2^52, for an integer-valued 0 <= k < 2^52, has k in its low
# mantissa bits, so k becomes an integer with an add and a subtract. AVX2 has no packed
# double -> int64 conversion; fptosi was split into 8 scalar conversions (measured: the
# lane tanh took 8.5 ns a value on Zen 1, 3 ns without).
_TWO52 = 4503599627370496.0
_TWO52_BITS = 0x4330000000000000


def tanh_intrinsic(ln2_hi, ln2_lo, inv_ln2, one_beyond, width=LANES):
    """An intrinsic tanh_lanes(a, o): a[o + l] = tanh(a[o + l]), l < width, with the
    operations of episodes.tanh in the same order on one vector (2^k from the exponent
    bits instead of a table: the same powers of two), so the same numbers. A width of
    several LANES makes LLVM interleave the independent 8-wide chains (the Horner chain of
    one vector is latency bound)."""
    f64 = ir.DoubleType()

    @intrinsic
    def tanh_lanes(typingctx, a, o):
        sig = types.void(a, o)

        def codegen(context, builder, signature, args):
            arr = context.make_array(signature.args[0])(context, builder, args[0])
            (o_v,) = _ints(context, builder, signature, args, (1,))
            vty = ir.VectorType(f64, width)
            ity = ir.VectorType(ir.IntType(64), width)

            def c(v):
                return ir.Constant(vty, [float(v)] * width)

            def ci(v):
                return ir.Constant(ity, [int(v)] * width)

            ptr = _vec_ptr(builder, arr.data, o_v, vty)
            x = builder.load(ptr, align=8)
            a_ = _vec_call(builder, "llvm.fabs", [x], vty)
            a_ = builder.select(builder.fcmp_ordered("<=", a_, c(one_beyond)), a_, c(one_beyond))
            y = builder.fmul(c(2.0), a_)
            k = _vec_call(builder, "llvm.floor", [builder.fadd(builder.fmul(y, c(inv_ln2)), c(0.5))], vty)
            r = builder.fsub(builder.fsub(y, builder.fmul(k, c(ln2_hi))), builder.fmul(k, c(ln2_lo)))
            # 1 + r (1 + r (1/2 + r (1/6 + ... r (1/479001600 + r / 6227020800))))
            p = builder.fdiv(r, c(6227020800))
            for fact in (479001600, 39916800, 3628800, 362880, 40320, 5040, 720, 120, 24, 6, 2):
                p = builder.fmul(r, builder.fadd(c(1 / fact), p))
            p = builder.fadd(c(1.0), builder.fmul(r, builder.fadd(c(1.0), p)))
            # 0 <= k <= 58 here: k_int = bits(k + 2^52) - bits(2^52), exactly fptosi(k).
            k_int = builder.sub(builder.bitcast(builder.fadd(k, c(_TWO52)), ity), ci(_TWO52_BITS))
            bits = builder.shl(builder.add(k_int, ci(1023)), ci(52))
            e = builder.fmul(p, builder.bitcast(bits, vty))
            t = builder.fsub(c(1.0), builder.fdiv(c(2.0), builder.fadd(e, c(1.0))))
            builder.store(_vec_call(builder, "llvm.copysign", [t, x], vty), ptr, align=8)
            return context.get_dummy_value()

        return sig, codegen

    return tanh_lanes
