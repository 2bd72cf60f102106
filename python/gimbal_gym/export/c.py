"""C99 code generation: one header and one source per controller, no allocation, no
dependency beyond the C standard library's <math.h>, <stdint.h> and <string.h>.

Every export has the same API (``NAME`` the ``name`` argument, e.g. ``gg_pid``):

    typedef struct { ... } NAME_state;             fixed-size arrays, per instance
    void NAME_init(NAME_state *s);                  clear the state (an episode start)
    void NAME_step(NAME_state *s, const float obs[NAME_OBS_DIM], NAME_out action[2]);
    void NAME_init_batch(NAME_state *s, int32_t n);                 n instances
    void NAME_step_batch(NAME_state *s, int32_t n, const float *obs, NAME_out *action);
    size_t NAME_state_size(void);
    void NAME_state_values(const NAME_state *s, double *out);       NAME_STATE_VALUES

``step`` reads the observation of ``gimbal_gym`` environments (observation.rs's layout),
clears the state first where its time field (index 14) is exactly 0, and writes the
normalized voltage u / u_max of each axis (``NAME_out`` is double for ``f64``, float
otherwise). The laws are those of ``crates/gimbal-core/src/control`` operation for
operation, so that the ``f64`` export gives the Rust policy's bits.

Precisions: ``f64`` (double), ``f32`` (float, the C library's float functions), ``q15`` and
``int8``: every stored quantity (the observation fields read, the state, the gains and
weights, the MLP's activations, the output) is a signed 16- or 8-bit integer with a
power-of-two full scale per quantity (calibrated on a closed-loop run, see
:mod:`gimbal_gym.export.parity`), rounded to nearest and saturated; classical laws do their
arithmetic in float between those stores, the MLP multiplies integers with 32- (int8) or
64-bit (q15) accumulators. ``delay = 1`` holds each action for one period: ``step`` returns
the action it computed at the previous sample (0 at an episode's start).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gimbal_gym.export import DELAYS, PRECISIONS, ExportError
from gimbal_gym.export.controllers import PREVIOUS_ACTION, TIME, Classical, Controller, Mlp

__all__ = ["CCode", "generate_c", "state_fields", "write_c"]

# physics/exp.rs, the exponential of the core's Stribeck term (PID-FF's feed-forward uses
# it): the same constants and operations, so the f64 export gives its bits.
_EXP_C = """
static const double gg_exp_taylor[14] = {
    1.0, 1.0, 0.5, 1.6666666666666666e-1, 4.1666666666666664e-2, 8.333333333333333e-3,
    1.388888888888889e-3, 1.984126984126984e-4, 2.48015873015873e-5, 2.755731922398589e-6,
    2.7557319223985893e-7, 2.505210838544172e-8, 2.08767569878681e-9, 1.6059043836821613e-10};

/* e^x as physics/exp.rs computes it: only IEEE additions and multiplications. */
static double gg_exp(double x) {
    const double round_shift = 6755399441055744.0;
    const double ln2_hi = 6.931471803691238e-1, ln2_lo = 1.9082149292705877e-10;
    const double *c = gg_exp_taylor;
    double xc = x < -708.0 ? -708.0 : (x > 709.0 ? 709.0 : x);
    double shifted = xc * 1.4426950408889634 + round_shift;
    double k = shifted - round_shift;
    double r = (xc - k * ln2_hi) - k * ln2_lo;
    double r2 = r * r, r4 = (r * r) * (r * r);
    double low = ((c[0] + c[1] * r) + (c[2] + c[3] * r) * r2)
        + ((c[4] + c[5] * r) + (c[6] + c[7] * r) * r2) * r4;
    double high = ((c[8] + c[9] * r) + (c[10] + c[11] * r) * r2) + (c[12] + c[13] * r) * r4;
    double p = low + high * (r4 * r4);
    int64_t sb, rb, e;
    uint64_t bits;
    double scale;
    memcpy(&sb, &shifted, sizeof sb);
    memcpy(&rb, &round_shift, sizeof rb);
    e = sb - rb;
    bits = (uint64_t)(e + 1023) << 52;
    memcpy(&scale, &bits, sizeof scale);
    if (x < -708.0) return 0.0;
    if (x > 709.0) return HUGE_VAL;
    return p * scale;
}
"""

_PID_FIELDS = ("integral", "derivative", "previous_error")
_FIELDS = {
    "pid": _PID_FIELDS,
    "adrc": ("z1", "z2", "z3", "previous_voltage", "previous_reference"),
    "pid-ff": (*_PID_FIELDS, "previous_friction", "previous_relative_rate"),
    "ppc": (),
}


def state_fields(ctrl: Controller) -> tuple[str, ...]:
    """The per-axis state fields of ``ctrl``'s C state, in ``state_values`` order."""
    if isinstance(ctrl, Mlp):
        return ("command", *(_PID_FIELDS if ctrl.residual_pid else ()))
    return _FIELDS[ctrl.kind]


def input_indices(ctrl: Controller) -> tuple[int, ...]:
    """The observation entries the law reads (each quantized in q15/int8)."""
    if isinstance(ctrl, Mlp):
        return tuple(range(ctrl.obs_dim))
    per_axis = {"pid": (0,), "adrc": (1, 2), "pid-ff": (0, 1), "ppc": (0, 3)}[ctrl.kind]
    idx = [7 * a + f for a in range(2) for f in per_axis]
    if ctrl.kind == "pid-ff":
        idx += [15, 16]
    if ctrl.kind == "ppc":
        idx.append(TIME)
    return tuple(sorted(idx))


@dataclass(frozen=True)
class CCode:
    """A generated export: its name, header and source text."""

    name: str
    header: str
    source: str
    precision: str
    delay: int


class _Arith:
    """Literals, types and stores of one precision."""

    def __init__(self, precision: str, scales: Mapping[str, float] | None):
        self.precision = precision
        self.fixed = precision in ("q15", "int8")
        self.real = "double" if precision == "f64" else "float"
        self.f = "" if precision == "f64" else "f"
        self.bits = {"q15": 16, "int8": 8}.get(precision, 0)
        self.store_t = {"q15": "int16_t", "int8": "int8_t"}.get(precision, self.real)
        self.scales = dict(scales or {})
        if self.fixed and not scales:
            raise ExportError(f"precision {precision}: needs calibrated full scales")

    def lit(self, x: float) -> str:
        """A constant: exact for f64, rounded to float for f32, and to a
        (bits - 1)-bit mantissa with a power-of-two exponent for q15/int8."""
        x = float(x)
        if math.isinf(x):
            return ("-" if x < 0 else "") + "HUGE_VAL"
        if self.fixed and x != 0.0:
            e = math.ceil(math.log2(abs(x)))
            step = 2.0 ** (e - (self.bits - 1))
            x = max(-(2 ** (self.bits - 1)), min(2 ** (self.bits - 1) - 1, round(x / step))) * step
        text = repr(x) if self.precision == "f64" else repr(float(np.float32(x)))
        if "e" not in text and "." not in text and "inf" not in text:
            text += ".0"
        return f"({text}{self.f})" if text.startswith("-") else text + self.f

    def fs(self, key: str) -> str:
        scale = float(self.scales.get(key, 1.0))
        return repr(float(np.float32(scale))) + "f"

    def load(self, field: str) -> str:
        if self.fixed:
            return f"q_load(s->{field}[a], {self.fs(field)})"
        return f"s->{field}[a]"

    def store(self, field: str, expr: str) -> str:
        if self.fixed:
            return f"s->{field}[a] = q_store({expr}, {self.fs(field)});"
        return f"s->{field}[a] = {expr};"

    def inp(self, index: int) -> str:
        if self.fixed:
            return f"q_in((float)obs[{index}], {self.fs(f'obs{index}')})"
        return f"(({self.real})obs[{index}])"

    def fn(self, name: str) -> str:
        return name + self.f

    def prelude(self) -> str:
        text = [
            f"typedef {self.real} real;",
            "static real clampr(real x, real lo, real hi) "
            "{ return x < lo ? lo : (x > hi ? hi : x); }",
        ]
        if self.fixed:
            qmax = 2 ** (self.bits - 1) - 1
            text += [
                f"#define QMAX {qmax}.0f",
                f"static {self.store_t} q_store(real x, real fs) {{",
                "    real v = x * (QMAX / fs);",
                "    v = v < 0.0f ? -floorf(-v + 0.5f) : floorf(v + 0.5f);",
                "    if (v > QMAX) v = QMAX;",
                "    if (v < -QMAX - 1.0f) v = -QMAX - 1.0f;",
                f"    return ({self.store_t})v;",
                "}",
                f"static real q_load({self.store_t} q, real fs) "
                "{ return (real)q * (fs / QMAX); }",
                "static real q_in(real x, real fs) { return q_load(q_store(x, fs), fs); }",
            ]
        return "\n".join(text) + "\n"


def _pid_c(ar: _Arith, p: Mapping[str, float], dt: float) -> str:
    """The law of control/pid.rs ``voltage_with_feedforward`` for axis ``a``."""
    tau, kd, kp, ki, u_max = (float(p[k]) for k in ("derivative_filter", "kd", "kp", "ki", "u_max"))
    ld, st, lit = ar.load, ar.store, ar.lit
    return f"""
/* control/pid.rs: P + conditional-integration I + filtered D, limited to +-u_max. */
static real pid_voltage(STATE *s, int a, real error, real feedforward) {{
    real previous, d, p, step, i, unclamped;
    if (s->primed[a]) {{
        previous = {ld("previous_error")};
    }} else {{
        {st("derivative", lit(0.0))}
        previous = error;
    }}
    d = ({lit(tau)} * {ld("derivative")} + {lit(kd)} * (error - previous)) / {lit(tau + dt)};
    p = {lit(kp)} * error;
    step = {lit(ki * dt)} * error;
    i = clampr({ld("integral")} + step, {lit(-u_max)}, {lit(u_max)});
    unclamped = p + i + d + feedforward;
    if ({ar.fn("fabs")}(unclamped) > {lit(u_max)} && step * unclamped > {lit(0.0)}) {{
        i = {ld("integral")}; /* this step would only deepen the saturation */
    }}
    {st("integral", "i")}
    {st("derivative", "d")}
    {st("previous_error", "error")}
    s->primed[a] = 1;
    return clampr(p + i + d + feedforward, {lit(-u_max)}, {lit(u_max)});
}}
"""


def _law_c(ar: _Arith, ctrl: Classical) -> str:
    """The per-axis law ``law_voltage(s, a, obs)`` (V) of a classical controller."""
    p, dt, lit, ld, st = ctrl.params, ctrl.dt, ar.lit, ar.load, ar.store
    if ctrl.kind == "pid":
        return (
            _pid_c(ar, p, dt)
            + f"""
static real law_voltage(STATE *s, int a, const float *obs) {{
    return pid_voltage(s, a, -{inp_axis(ar, 0)}, {lit(0.0)});
}}
"""
        )
    if ctrl.kind == "adrc":
        oo, oc, b0, u_max = (float(p[k]) for k in ("omega_o", "omega_c", "b0", "u_max"))
        beta = math.exp(-oo * dt)
        m = 1.0 - beta
        l1, l2, l3 = (
            1.0 - beta * beta * beta,
            1.5 * m * m * (1.0 + beta) / dt,
            m * m * m / (dt * dt),
        )
        return f"""
/* control/adrc.rs: linear ADRC, a discrete ESO (triple pole at exp(-omega_o dt)). */
static real law_voltage(STATE *s, int a, const float *obs) {{
    real rate = {inp_axis(ar, 2)}, reference = {inp_axis(ar, 1)};
    real z1, z2, z3, reference_rate, u0, u;
    if (s->primed[a]) {{
        real bu = {lit(b0)} * {ld("previous_voltage")};
        real p1, p2, innovation;
        z1 = {ld("z1")}; z2 = {ld("z2")}; z3 = {ld("z3")};
        p1 = z1 + {lit(dt)} * z2 + {lit(0.5 * dt * dt)} * (z3 + bu);
        p2 = z2 + {lit(dt)} * (z3 + bu);
        innovation = rate - p1;
        {st("z1", f"p1 + {lit(l1)} * innovation")}
        {st("z2", f"p2 + {lit(l2)} * innovation")}
        {st("z3", f"z3 + {lit(l3)} * innovation")}
    }} else {{
        {st("z1", "rate")}
        {st("z2", lit(0.0))}
        {st("z3", lit(0.0))}
        {st("previous_reference", "reference")}
    }}
    z1 = {ld("z1")}; z2 = {ld("z2")}; z3 = {ld("z3")};
    reference_rate = (reference - {ld("previous_reference")}) / {lit(dt)};
    u0 = {lit(oc * oc)} * (reference - z1) + {lit(2.0 * oc)} * (reference_rate - z2);
    u = clampr((u0 - z3) / {lit(b0)}, {lit(-u_max)}, {lit(u_max)});
    {st("previous_voltage", "u")}
    {st("previous_reference", "reference")}
    s->primed[a] = 1;
    return u;
}}
"""
    if ctrl.kind == "pid-ff":
        pl = ctrl.plant
        exp = "gg_exp" if ar.precision == "f64" else "expf"
        return (
            (_EXP_C if ar.precision == "f64" else "")
            + _pid_c(ar, p, dt)
            + f"""
/* control/pid_ff.rs: the nominal Stribeck friction at v, sgn replaced by a ramp. */
static real friction(real v) {{
    real ramp = clampr(v / {lit(p["friction_smoothing"])}, {lit(-1.0)}, {lit(1.0)});
    real r = v * {lit(1.0 / pl["v_s"])};
    real stribeck = {lit(pl["F_s"] - pl["F_c"])} * {exp}(-r * r);
    return ramp * ({lit(pl["F_c"])} + stribeck) + {lit(pl["B_v"])} * v;
}}

static real law_voltage(STATE *s, int a, const float *obs) {{
    real error = -{inp_axis(ar, 0)};
    real rate = {inp_axis(ar, 1)} + (a == 0 ? {ar.inp(15)} : {ar.inp(16)});
    int primed = s->primed[a];
    real previous_rate = primed ? {ld("previous_relative_rate")} : rate;
    real ahead = rate + {lit(p["friction_anticipation"])} * (rate - previous_rate) / {lit(dt)};
    real f = friction(ahead);
    real previous_f = primed ? {ld("previous_friction")} : f;
    real feedforward = ({lit(pl["R_a"])} * f + {lit(pl["L_a"])} * (f - previous_f) / {lit(dt)})
        * {lit(1.0 / (pl["C_m"] * pl["k_PWM"]))};
    {st("previous_friction", "f")}
    {st("previous_relative_rate", "rate")}
    return pid_voltage(s, a, error, feedforward);
}}
"""
        )
    if ctrl.kind == "ppc":
        names = ("k1", "k2", "kappa1", "theta1", "h_inf1", "delta1", "kappa2", "theta2", "h_inf2")
        k1, k2, ka1, th1, hi1, d1, ka2, th2, hi2 = (float(p[k]) for k in names)
        d2, u_max = float(p["delta2"]), float(p["u_max"])
        exp, log1p = ar.fn("exp"), ar.fn("log1p")
        return f"""
/* task/envelope.rs: csch(kappa t + theta) + h_inf, as 2 e^-x / (1 - e^-2x). */
static real envelope(real kappa, real theta, real h_inf, real t) {{
    real e = {exp}(-(kappa * t + theta));
    return {lit(2.0)} * e / ({lit(1.0)} - e * e) + h_inf;
}}

/* control/ppc.rs transformed_error: 2 atanh(mu / delta) (Rust's atanh: 0.5 ln_1p(2x/(1-x))),
   +-inf outside (-delta, delta). */
static real transformed(real mu, real delta) {{
    real x;
    if (mu >= delta) return HUGE_VAL;
    if (mu <= -delta) return -HUGE_VAL;
    x = mu / delta;
    return {lit(2.0)} * ({lit(0.5)} * {log1p}(({lit(2.0)} * x) / ({lit(1.0)} - x)));
}}

static real law_voltage(STATE *s, int a, const float *obs) {{
    real e1 = {inp_axis(ar, 0)}, x2 = {inp_axis(ar, 3)}, t = {ar.inp(TIME)};
    real mu1 = e1 / envelope({lit(ka1)}, {lit(th1)}, {lit(hi1)}, t);
    real a2 = -{lit(k1)} * transformed(mu1, {lit(d1)});
    real mu2 = (x2 - a2) / envelope({lit(ka2)}, {lit(th2)}, {lit(hi2)}, t);
    (void)s;
    return clampr(-{lit(k2)} * transformed(mu2, {lit(d2)}), {lit(-u_max)}, {lit(u_max)});
}}
"""
    raise ExportError(f"no C export for {ctrl.kind!r}")


def inp_axis(ar: _Arith, field: int) -> str:
    """The observation field ``field`` of axis ``a`` (7 a + field)."""
    return f"(a == 0 ? {ar.inp(field)} : {ar.inp(7 + field)})"


def _array(name: str, ctype: str, values: np.ndarray, fmt: str) -> str:
    flat = ", ".join(
        fmt.format(float(v)) if "f" in fmt or "r" in fmt else str(int(v)) for v in values.ravel()
    )
    return f"static const {ctype} {name}[{values.size}] = {{{flat}}};\n"


def _mlp_c(ar: _Arith, ctrl: Mlp, scales: Mapping[str, float], command_from_obs: bool) -> str:
    """The actor of an SB3 agent: normalization, layers, deterministic action, clip and
    the residual composition, writing the normalized voltage of both axes into y. With
    ``command_from_obs`` the previous command is read from the observation (what the
    residual task shows the agent) instead of the state: the open-loop check's variant."""
    real = ar.real
    lit = ar.lit
    out = []
    dims = [ctrl.obs_dim] + [w.shape[0] for w, _ in ctrl.layers]
    if ctrl.obs_mean is not None and ctrl.obs_std is not None:
        out.append(_array("OBS_MEAN", "double", ctrl.obs_mean, "{!r}"))
        out.append(_array("OBS_STD", "double", ctrl.obs_std, "{!r}"))
    for k, (w, b) in enumerate(ctrl.layers):
        if ar.fixed:
            qmax = 2 ** (ar.bits - 1) - 1
            fs_w = float(scales[f"weight{k}"])
            wq = np.clip(np.round(w.astype(np.float64) * (qmax / fs_w)), -qmax - 1, qmax)
            out.append(_array(f"W{k}", ar.store_t, wq, "{}"))
            out.append(f"#define W{k}_SCALE {float(np.float32(fs_w / qmax))!r}f\n")
        else:
            out.append(_array(f"W{k}", real, w.astype(np.float64), "{!r}" + ar.f))
        out.append(_array(f"B{k}", real, b.astype(np.float64), "{!r}" + ar.f))
    act = {"tanh": ar.fn("tanh") + "(v)", "relu": f"(v > {lit(0.0)} ? v : {lit(0.0)})"}[
        ctrl.activation
    ]
    lines = [
        "static void mlp(STATE *s, const float *obs, real y[2]) {",
        f"    real x[{max(dims)}], h[{max(dims)}], c[2];",
        "    int i, j, a;",
    ]
    if ar.fixed:
        acc_t = "int64_t" if ar.bits == 16 else "int32_t"
        lines.append(f"    {ar.store_t} xq[{max(dims)}];")
    lines.append(f"    for (i = 0; i < {ctrl.obs_dim}; i++) {{")
    pa0, pa1 = PREVIOUS_ACTION
    c0, c1 = (ar.load("command").replace("[a]", f"[{a}]") for a in (0, 1))
    if command_from_obs:
        lines.append("        double o = (double)obs[i];")
    else:
        lines.append(
            f"        double o = i == {pa0} ? (double)(float){c0} : "
            f"(i == {pa1} ? (double)(float){c1} : (double)obs[i]);"
        )
    if ctrl.obs_mean is not None:
        clip = ctrl.clip_obs
        lines.append("        o = (o - OBS_MEAN[i]) / OBS_STD[i];")
        lines.append(f"        o = o < -{clip!r} ? -{clip!r} : (o > {clip!r} ? {clip!r} : o);")
    # SB3 hands the network float32 observations.
    lines.append("        x[i] = (real)(float)o;")
    lines.append("    }")
    for k, (w, _) in enumerate(ctrl.layers):
        n_out, n_in = w.shape
        last = k == len(ctrl.layers) - 1
        if ar.fixed:
            lines.append(
                f"    for (i = 0; i < {n_in}; i++) xq[i] = q_store(x[i], {ar.fs(f'act{k}')});"
            )
            lines.append(f"    for (j = 0; j < {n_out}; j++) {{")
            lines.append(f"        {acc_t} acc = 0;")
            lines.append("        real v;")
            lines.append(
                f"        for (i = 0; i < {n_in}; i++) "
                f"acc += ({acc_t})W{k}[j * {n_in} + i] * xq[i];"
            )
            lines.append(
                f"        v = (real)acc * (W{k}_SCALE * ({ar.fs(f'act{k}')} / QMAX)) + B{k}[j];"
            )
        else:
            lines.append(f"    for (j = 0; j < {n_out}; j++) {{")
            lines.append(f"        real v = B{k}[j];")
            lines.append(f"        for (i = 0; i < {n_in}; i++) v += W{k}[j * {n_in} + i] * x[i];")
        lines.append("        h[j] = v;" if last else f"        h[j] = {act};")
        lines.append("    }")
        lines.append(f"    for (j = 0; j < {n_out}; j++) x[j] = h[j];")
    lines.append("    for (a = 0; a < 2; a++) {")
    mean = f"{ar.fn('tanh')}(x[a])" if ctrl.squash else "x[a]"
    # SB3's action is float32, clipped to the action space; the task widens it.
    lines.append(f"        c[a] = clampr((real)(float){mean}, {lit(-1.0)}, {lit(1.0)});")
    if ctrl.residual_pid:
        inv = 1.0 / ctrl.u_max
        lines.append(
            f"        y[a] = clampr(pid_voltage(s, a, -{inp_axis(ar, 0)}, {lit(0.0)}) * {lit(inv)} "
            f"+ {lit(ctrl.residual_scale)} * c[a], {lit(-1.0)}, {lit(1.0)});"
        )
    else:
        lines.append("        y[a] = c[a];")
    lines.append(f"        {ar.store('command', 'c[a]')}")
    lines.append("    }")
    lines.append("}")
    pid = _pid_c(ar, ctrl.residual_pid, ctrl.dt) if ctrl.residual_pid else ""
    return pid + "".join(out) + "\n".join(lines) + "\n"


def generate_c(
    ctrl: Controller,
    name: str,
    precision: str = "f64",
    delay: int = 0,
    scales: Mapping[str, float] | None = None,
    note: str = "",
    command_from_obs: bool = False,
) -> CCode:
    """The C export of ``ctrl`` as ``NAME.h`` / ``NAME.c`` text.

    Raises:
        ExportError: an unknown precision or delay, a bad name, or q15/int8 without
            ``scales`` (the calibrated full scale of each quantity).
    """
    if precision not in PRECISIONS:
        raise ExportError(f"--precision {precision!r}: expected one of {', '.join(PRECISIONS)}")
    if delay not in DELAYS:
        raise ExportError(f"--delay {delay!r}: expected 0 or 1 (control periods)")
    if not name.isidentifier() or not name.isascii():
        raise ExportError(f"name {name!r}: must be a C identifier")
    ar = _Arith(precision, scales)
    up = name.upper()
    fields = state_fields(ctrl)
    out_t = "double" if precision == "f64" else "float"
    members = [f"    {ar.store_t} {f}[2];" for f in fields]
    if ctrl.kind != "ppc":
        members.append("    uint8_t primed[2]; /* 0 until the first sample after init */")
    if delay:
        members.append(f"    {out_t} held[2]; /* the action computed one period earlier */")
    if not members:
        members.append("    uint8_t unused; /* PPC is stateless */")
    n_values = 2 * len(fields)
    label = ctrl.label
    header = f"""/* {name}.h: {label} exported by gimbal-gym ({precision}, delay {delay}).
{note}
   Observation: the gimbal_gym layout (per axis a: rate error 7a, reference 7a+1, rate 7a+2,
   torque 7a+3, envelope bound 7a+4, normalized error 7a+5, previous action 7a+6; time since
   reset 14; privileged: carrier rate 15+a). Output: normalized voltage u/u_max in [-1, 1]
   per axis (pitch, yaw). The state is cleared by init and wherever obs[14] == 0. */
#ifndef {up}_H
#define {up}_H
#include <stddef.h>
#include <stdint.h>

#define {up}_OBS_DIM {ctrl.obs_dim}
#define {up}_DT {ctrl.dt!r}
#define {up}_U_MAX {ctrl.u_max!r}
#define {up}_DELAY {delay}
#define {up}_PRECISION "{precision}"
#define {up}_STATE_VALUES {n_values}

typedef {out_t} {name}_out;

typedef struct {{
{chr(10).join(members)}
}} {name}_state;

/* Clears the state: call once per instance before the first step (and at a reset). */
void {name}_init({name}_state *s);
/* One control period: reads obs, writes the normalized voltage of both axes. */
void {name}_step({name}_state *s, const float obs[{up}_OBS_DIM], {name}_out action[2]);
/* The same over n instances laid out contiguously (obs n x OBS_DIM, action n x 2). */
void {name}_init_batch({name}_state *s, int32_t n);
void {name}_step_batch({name}_state *s, int32_t n, const float *obs, {name}_out *action);
size_t {name}_state_size(void);
/* The state fields ({", ".join(fields) or "none"}), both axes each, as doubles. */
void {name}_state_values(const {name}_state *s, double *out);

#endif
"""
    law = (
        _law_c(ar, ctrl)
        if isinstance(ctrl, Classical)
        else _mlp_c(ar, ctrl, scales or {}, command_from_obs)
    )
    values = "\n".join(
        f"    out[{2 * k + a}] = (double){ar.load(f).replace('[a]', f'[{a}]')};"
        for k, f in enumerate(fields)
        for a in range(2)
    )
    if isinstance(ctrl, Classical):
        per_axis = ["        real y = law_voltage(s, a, obs) * " + ar.lit(1.0 / ctrl.u_max) + ";"]
        head = "    int a;\n"
        pre = ""
    else:
        per_axis = ["        real y = y2[a];"]
        head = "    int a;\n    real y2[2];\n"
        pre = "    mlp(s, obs, y2);\n"
    if ar.fixed:
        per_axis.append("        y = q_in(y, 1.0f); /* the output register */")
    if delay:
        per_axis.append(f"        action[a] = s->held[a];\n        s->held[a] = ({out_t})y;")
    else:
        per_axis.append(f"        action[a] = ({out_t})y;")
    source = f"""/* {name}.c: {label} exported by gimbal-gym ({precision}, delay {delay}).
   C99, no allocation; compile with -ffp-contract=off (or -std=c99) so that no multiply-add
   is fused. See {name}.h for the API. */
#include "{name}.h"

#include <math.h>
#include <string.h>

#define STATE {name}_state
{ar.prelude()}
{law}
void {name}_init({name}_state *s) {{
    memset(s, 0, sizeof *s);
}}

void {name}_step({name}_state *s, const float obs[{up}_OBS_DIM], {name}_out action[2]) {{
{head}    if (obs[{TIME}] == 0.0f) {name}_init(s); /* the first observation of an episode */
{pre}    for (a = 0; a < 2; a++) {{
{chr(10).join(per_axis)}
    }}
}}

void {name}_init_batch({name}_state *s, int32_t n) {{
    int32_t k;
    for (k = 0; k < n; k++) {name}_init(s + k);
}}

void {name}_step_batch({name}_state *s, int32_t n, const float *obs, {name}_out *action) {{
    int32_t k;
    for (k = 0; k < n; k++) {name}_step(s + k, obs + (size_t)k * {up}_OBS_DIM, action + 2 * k);
}}

size_t {name}_state_size(void) {{
    return sizeof({name}_state);
}}

void {name}_state_values(const {name}_state *s, double *out) {{
    (void)s;
    (void)out;
{values}
}}
"""
    return CCode(name, header, source, precision, delay)


def write_c(code: CCode, out: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Writes ``NAME.h`` and ``NAME.c`` into the directory ``out``; returns their paths."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    h, c = d / f"{code.name}.h", d / f"{code.name}.c"
    h.write_text(code.header, encoding="utf-8")
    c.write_text(code.source, encoding="utf-8")
    return h, c
