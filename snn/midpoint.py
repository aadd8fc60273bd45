"""The midpoint step and the spike rule of one cell, written once (docs/model.md §1).

Every kernel (``kernels.advance`` for any network, ``latch_lanes`` for many
latch modules side by side) calls these scalar functions; the compiler
inlines them, so each layout gets the same operations in the same order and
the same numbers, bit for bit. They work in the precision of their inputs:
the constants they need are made from ``dt`` (``dt / dt`` is exactly 1), so a
float32 kernel stays float32.

A cell's state is a tuple (v mV, u pA, x, y). ``drive`` is (summed synaptic
conductance g nS, sum of g Vn_pre plus the external current, nS mV + pA),
held over the (sub)step. ``cell`` is (a 1/ms, b nS, k nS/mV, Vr mV, Vt mV,
1/C 1/pF, 1/tau 1/ms); ``spike`` is (c mV, d pA, Vp mV).
"""

from __future__ import annotations

from snn.jit import njit


@njit(cache=True, inline="always")
def substep(state, at, drive, cell, h):
    """``state`` advanced by ``h`` ms with the slopes taken at ``at``.

    ``substep(s, s, drive, cell, dt / 2)`` is the half step of the midpoint
    method; ``substep(s, half, drive_at_half, cell, dt)`` the full step.
    """
    v, u, x, y = state
    vm, um, xm, ym = at
    g, gv = drive
    a, b, k, vr, vt, inv_c, inv_tau = cell
    current = gv - vm * g
    return (
        v + h * (k * (vm - vr) * (vm - vt) - um + current) * inv_c,
        u + h * a * (b * (vm - vr) - um),
        x + h * ym * inv_tau,
        y - h * (ym + ym + xm) * inv_tau,
    )


@njit(cache=True, inline="always")
def spike_reset(state, spike, one):
    """The spike rule: v <- c, u <- u + d, y <- y + 1 (``one`` is 1 in the state's precision)."""
    v, u, x, y = state
    c, d, _ = spike
    return (c, u + d, x, y + one)


@njit(cache=True, inline="always")
def spike_within_step(old, new, drive, cell, spike, dt):
    """Finish a step of ``dt`` ms in which ``v`` crossed ``Vp``: returns (state at the end, fraction at the spike).

    The crossing is placed by linear interpolation between ``old`` (the
    state before the step) and ``new`` (the step's result); the spike rule is
    applied there and the rest of the step is integrated from the reset state
    by the midpoint method, with the cell's drive held at ``drive`` (its value
    at the step's half).
    """
    one = dt / dt
    v0, u0, x0, y0 = old
    v1, u1, x1, y1 = new
    theta = (spike[2] - v0) / (v1 - v0)
    if theta < one - one:
        theta = one - one
    at_spike = (v0, u0 + theta * (u1 - u0), x0 + theta * (x1 - x0), y0 + theta * (y1 - y0))
    reset = spike_reset(at_spike, spike, one)
    rest = (one - theta) * dt
    half = substep(reset, reset, drive, cell, rest / (one + one))
    return substep(reset, half, drive, cell, rest), theta
