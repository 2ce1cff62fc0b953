"""A controller for a lab rig as self-contained C99: :func:`export_c`.

The exported controller is one sample of the rig loop's controller side
(:class:`underact.loops.RigLoop`), as the engine runs it:

1. the encoder counts as positions, ``res * count`` (rad or m, zero where the model's
   angle is zero: the pendulum upright), then Quanser's velocity filters A s/(s + A) by
   Tustin (the sensor's ``_update`` hook, :mod:`underact.sensors.lab`);
2. the normal form's domain check and z (eq. 7) of that measured state, and the law: its
   command u at the sample instant (eq. 51 for the finite-time designs);
3. the controller's own state (Theta_hat of eq. 55, the estimator of a) integrated over the
   sample period by ``substeps`` classical RK4 steps, the measured state held, exactly as
   the engine integrates it (its step ``dt``);
4. u in volts through the nominal motor, the back-EMF compensated with the velocity
   *estimate*, clipped to the amplifier's +-v_max (the motor's ``_volts`` hook).

Every function of steps 1, 2 and 4 and the law's right-hand side of step 3 is the C
translation (:mod:`underact.export.translate`) of the hook the engine compiles; the parameters
and the design are the parts' packed vectors, written as named constant arrays. The
step's own sequence (this module's template) is the loop's RK4 of
:mod:`underact.simulation.loop`, restricted to the controller's state.

What the simulated rig does and a rig cannot (where the exported controller differs from
the engine's rig loop): the engine's motor element compensates the back-EMF with the
plant's true velocity at every RK4 stage, and its domain check also reads the true state;
the exported controller has the estimate and the encoders only. The software-in-the-loop
run (:mod:`underact.export.sil`) measures what that changes.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from .._version import __version__
from ..errors import ConfigError
from ..parts import STATUS_DOMAIN, STATUS_NONFINITE
from .translate import C_HELPERS, CModule, Unsupported, _literal

__all__ = ["CExport", "export_c", "export_parts", "ExportParts"]

_PREFIX = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,30}$")


@dataclass(frozen=True)
class ExportParts:
    """What an exported controller is built from: the controller, its normal form, the
    sensor and the motor element, their packed vectors, and the sampling."""

    controller: object
    normal_form: object
    sensor: object  # underact.sensors.lab.LabSensors
    motor: object  # underact.elements.dc_motor.DCMotor (its nominal side converts)
    dt: float  # the controller's integration step (s)
    substeps: int  # RK4 steps of dt per sample
    p_sensor: np.ndarray
    p_nf: np.ndarray
    p_ctrl: np.ndarray
    p_motor: np.ndarray
    w0: np.ndarray
    n_scratch: int
    plant: str
    loop: dict = field(default_factory=dict)

    @property
    def period(self) -> float:
        """The sample period (s)."""
        return self.dt * self.substeps

    @property
    def resolution(self) -> tuple:
        """The encoders' resolutions (q_a, q_u), units per count."""
        return tuple(self.sensor.resolution)


def export_parts(controller, plant: str, loop, *, dt: float = 1e-4) -> ExportParts:
    """The parts of ``controller`` (built on the nominal plant of the plant entry ``plant``)
    under the rig loop ``loop`` (:class:`underact.loops.RigLoop`) at integration step
    ``dt``: a ConfigError where the plant has no motor or encoders, a velocity filter is
    off, or the controller carries its own elements."""
    from ..controllers.wrapped import Wrapped
    from ..elements.dc_motor import DCMotor
    from ..loops import RigLoop
    from ..registry import plant_entry

    if not isinstance(loop, RigLoop):
        raise ConfigError("--loop: a controller is exported for the rig loop (--loop rig)")
    entry = plant_entry(plant)
    loop.check_entry(entry)
    if isinstance(controller, Wrapped):
        raise ConfigError(f"export: controller {controller.name!r} carries elements "
                          f"({', '.join(type(e).__name__ for e in controller.elements)}); "
                          f"export the bare design (the amplifier's limit is in the export)")
    if any(a <= 0 for a in loop.velocity_bandwidth):
        raise ConfigError(f"--velocity-bandwidth: an exported controller estimates both "
                          f"velocities from its encoders; give two bandwidths > 0 (1/s), got "
                          f"{loop.velocity_bandwidth}")
    if controller.normal_form is None:
        raise ConfigError(f"export: controller {controller.name!r} has no normal form")
    substeps = loop.steps(dt)
    sensor = loop.sensor(entry, dt, 0)
    motor = DCMotor(entry.motor)
    w0 = np.asarray(controller.initial_state(), float)
    return ExportParts(controller, controller.normal_form, sensor, motor, float(dt), substeps,
                       sensor.packed(dt=dt, n_states=4), np.asarray(controller.normal_form.packed(),
                                                                    float),
                       np.asarray(controller.packed(), float), motor.packed(dt=dt), w0,
                       int(controller.scratch_size()), plant, loop.to_dict())


@dataclass(frozen=True)
class CExport:
    """An exported controller: the header, the source and a software-in-the-loop driver
    (``main`` reading ``t count_a count_u`` lines, writing ``volts u status``), by file name."""

    prefix: str
    files: dict  # name -> text
    parts: ExportParts
    functions: tuple  # the translated hooks (module.qualname)

    def write(self, directory) -> list:
        """Write the files into ``directory`` (created); their paths."""
        from pathlib import Path

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        out = []
        for name, text in self.files.items():
            (d / name).write_text(text)
            out.append(d / name)
        return out


def _array(name: str, values, labels=None) -> list[str]:
    vals = [float(v) for v in values]
    if not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"export: {name} holds a value that is not finite")
    n = max(1, len(vals))
    lines = [f"static const double {name}[{n}] = {{"]
    if not vals:
        return [f"static const double {name}[1] = {{0.0}};  /* empty */"]
    for i, v in enumerate(vals):
        lab = f"  /* [{i}] {labels[i]} */" if labels is not None and i < len(labels) else ""
        lines.append(f"    {_literal(v)},{lab}")
    return lines + ["};"]


def _labels(part, n: int) -> list:
    """The names of a packed vector's entries where its part has a layout (else indices)."""
    import sys

    mod = sys.modules.get(type(part).__module__)
    for attr in ("_H", "_P"):
        lay = getattr(mod, attr, None)
        if lay is not None and hasattr(lay, "_fields"):
            names = list(lay._fields)
            return names + [f"(array entry {i - len(names)})" for i in range(len(names), n)]
    return [""] * n


def export_c(controller, plant: str, loop, *, dt: float = 1e-4, prefix: str = "ua_ctrl",
             design_name: str | None = None) -> CExport:
    """``controller`` for the rig of plant entry ``plant`` as C99 (see the module docstring):
    ``{prefix}.h``, ``{prefix}.c`` and ``{prefix}_sil.c``. The functions are
    ``{prefix}_init``, ``{prefix}_reset`` and ``{prefix}_step``; a construct of a hook the
    translator cannot write is a ConfigError naming it."""
    if not _PREFIX.match(prefix or ""):
        raise ConfigError(f"--prefix: a C identifier of 1 to 31 letters, digits and '_', "
                          f"starting with a letter, got {prefix!r}")
    parts = export_parts(controller, plant, loop, dt=dt)
    mod = CModule(prefix)
    P = prefix.upper()
    from ..elements.dc_motor import _volts
    from ..sensors.lab import _update

    ch = type(controller).hooks.functions
    nh = type(parts.normal_form).hooks.functions
    try:
        f_update, _, _ = mod.function(_update, ("a", "a", "d", "d", "d", "d"))
        f_dom, _, _ = mod.function(nh["in_domain"], ("a", "a"))
        f_nf, _, _ = mod.function(nh["to_normal"], ("a", "a", "a"))
        f_law, law_ret, _ = mod.function(ch["law"], ("d", "a", "a", "a", "a", "a", "a"))
        f_check, check_ret, _ = mod.function(ch["check"], ("a", "a"))
        f_volts, volts_ret, _ = mod.function(_volts, ("d", "d", "a"))
    except Unsupported as exc:
        raise ConfigError(f"export: {exc}") from None
    if law_ret not in ("d", "i") or check_ret not in ("i", "b") or not isinstance(volts_ret,
                                                                               tuple):
        raise ConfigError(f"export: unexpected hook results (law {law_ret}, check "
                          f"{check_ret}, volts {volts_ret})")
    roots = [f_update, f_dom, f_nf, f_law, f_check, f_volts]
    name = design_name or controller.name
    functions = tuple(f"{py.__module__}.{py.__qualname__}"
                      for _, _, _, py in mod.functions.values())
    n_w = parts.w0.size
    files = {
        f"{prefix}.h": _header(parts, prefix, P, name, controller),
        f"{prefix}.c": _source(parts, mod, roots, prefix, P, name,
                               (f_update, f_dom, f_nf, f_law, f_check, f_volts), n_w),
        f"{prefix}_sil.c": _sil_main(prefix),
    }
    return CExport(prefix, files, parts, functions)


def _banner(parts: ExportParts, name: str, plant: str) -> list[str]:
    lp = parts.loop
    loop = (f"rate {lp['rate']:g} Hz, velocity filters A = {lp['velocity_bandwidth'][0]:g} and "
            f"{lp['velocity_bandwidth'][1]:g} 1/s")
    return [f" * Generated by underact {__version__} (`underact export`): do not edit; export "
            f"again.", f" * Design {name!r} on plant {plant!r}, for the rig loop ({loop}).",
            f" * Sampled at {1.0 / parts.period:g} Hz (period {parts.period:g} s); the "
            f"controller's state integrated", f" * by {parts.substeps} RK4 steps of "
            f"{parts.dt:g} s per sample."]


def _header(parts: ExportParts, prefix: str, P: str, name: str, controller) -> str:
    codes = dict(controller.check_reasons())
    status = [f"#define {P}_STATUS_OK 0",
              f"#define {P}_STATUS_DOMAIN {STATUS_DOMAIN}  /* the pendulum left the region "
              f"where the normal form exists */",
              f"#define {P}_STATUS_NONFINITE {STATUS_NONFINITE}  /* the command or the "
              f"controller's state stopped being finite */"]
    for code, reason in sorted(codes.items()):
        macro = re.sub(r"\W+", "_", reason).strip("_").upper()
        status.append(f"#define {P}_STATUS_{macro} {code}  /* the controller's check: "
                      f"{reason} */")
    n_w, n_s = parts.w0.size, parts.n_scratch
    ra, ru = parts.resolution
    mot = parts.motor.nominal
    lines = ["/*", f" * {prefix}.h: a controller for a lab rig, in C99.", *_banner(
        parts, name, parts.plant), " *",
        " * Call the init function once, then the step function once per sample period, at",
        " * the sample instant, with the two encoder counts; write the volts it returns to",
        " * the amplifier. A nonzero status is latched: the step returns it and 0 V until",
        " * reset. No heap, no global mutable state, nothing beyond <math.h>.",
        " */", f"#ifndef {P}_H", f"#define {P}_H", "",
        f"#define {P}_SAMPLE_RATE_HZ {_literal(1.0 / parts.period)}",
        f"#define {P}_SAMPLE_PERIOD_S {_literal(parts.period)}",
        f"#define {P}_SUBSTEPS {parts.substeps}  /* RK4 steps of the controller's state per "
        f"sample */",
        f"#define {P}_RES_A {_literal(float(ra))}  /* actuated encoder, rad (or m) per count */",
        f"#define {P}_RES_U {_literal(float(ru))}  /* pendulum encoder, rad per count; count 0 "
        f"upright */",
        f"#define {P}_V_MAX {_literal(float(mot.v_max))}  /* V, the amplifier's limit */",
        f"#define {P}_N_W {n_w}  /* the controller's own states */",
        f"#define {P}_N_D 7  /* the sensor's: measured state, started, clean velocities */",
        f"#define {P}_N_SCRATCH {n_s}", "", *status, "",
        "typedef struct {",
        f"    double w[{max(1, n_w)}];  /* the controller's state (Theta_hat, eq. 55, ...) */",
        f"    double d[{P}_N_D];  /* [q_a, q_a', q_u, q_u'] measured, started, clean "
        f"velocities */",
        "    double z[4];  /* the normal coordinates of the measured state (eq. 7) */",
        f"    double k1[{max(1, n_w)}], k2[{max(1, n_w)}], k3[{max(1, n_w)}], "
        f"k4[{max(1, n_w)}], tmp[{max(1, n_w)}];",
        f"    double scratch[{max(1, n_s)}];",
        "    double u;  /* the last command, N m (or N), before the motor model */",
        "    double volts;  /* the last output, V */",
        "    long samples;  /* samples taken since init or reset */",
        "    int status;  /* 0, or the latched fault */",
        f"}} {prefix}_state;", "",
        f"void {prefix}_init({prefix}_state *s);",
        f"void {prefix}_reset({prefix}_state *s);",
        f"int {prefix}_step({prefix}_state *s, double t, const long counts[2], "
        f"double *out_volts);", "", f"#endif /* {P}_H */", ""]
    return "\n".join(lines)


def _source(parts: ExportParts, mod: CModule, roots, prefix, P, name, fns, n_w) -> str:
    f_update, f_dom, f_nf, f_law, f_check, f_volts = fns
    nw = max(1, n_w)
    iv = int(parts.motor.velocity_index)
    consts = (_array(f"{P}_P_SENSOR", parts.p_sensor, _labels(parts.sensor, parts.p_sensor.size))
              + _array(f"{P}_P_NF", parts.p_nf, _labels(parts.normal_form, parts.p_nf.size))
              + _array(f"{P}_P_CTRL", parts.p_ctrl, _labels(parts.controller, parts.p_ctrl.size))
              + _array(f"{P}_P_MOTOR", parts.p_motor, _labels(parts.motor, parts.p_motor.size))
              + _array(f"{P}_W0", parts.w0))
    n = {k: max(1, getattr(parts, k).size) for k in ("p_sensor", "p_nf", "p_ctrl", "p_motor")}
    law = (f"{f_law}(%s, s->d, 4, s->z, 4, %s, {n_w}, {P}_P_CTRL, {n['p_ctrl']}, %s, {n_w}, "
           f"s->scratch, {parts.n_scratch})")
    step = f"""
void {prefix}_reset({prefix}_state *s) {{
    int j;
    for (j = 0; j < {nw}; j++) {{
        s->w[j] = {P}_W0[j];
        s->k1[j] = s->k2[j] = s->k3[j] = s->k4[j] = s->tmp[j] = 0.0;
    }}
    for (j = 0; j < {P}_N_D; j++) {{
        s->d[j] = 0.0;
    }}
    for (j = 0; j < 4; j++) {{
        s->z[j] = 0.0;
    }}
    for (j = 0; j < {max(1, parts.n_scratch)}; j++) {{
        s->scratch[j] = 0.0;
    }}
    s->u = 0.0;
    s->volts = 0.0;
    s->samples = 0;
    s->status = {P}_STATUS_OK;
}}

void {prefix}_init({prefix}_state *s) {{
    {prefix}_reset(s);
}}

static int {prefix}_fault({prefix}_state *s, int status, double *out_volts) {{
    s->status = status;
    s->volts = 0.0;
    *out_volts = 0.0;
    return status;
}}

/*
 * One sample: the encoders, the velocity filters, the law's command u at the sample
 * instant, the controller's state over the sample period (RK4, the measured state held, as
 * the engine integrates it), and u in volts, clipped. Returns 0 or the latched fault.
 */
int {prefix}_step({prefix}_state *s, double t, const long counts[2], double *out_volts) {{
    const double h = {_literal(parts.dt)};
    const double half = 0.5 * h;
    const double sixth = h / 6.0;
    double u = 0.0, v = 0.0, flag = 0.0, ti = t;
    int i, j, st;
    int bad = 0;
    *out_volts = 0.0;
    if (s->status != {P}_STATUS_OK) {{
        return s->status;
    }}
    /* the readings (rad or m) and the velocity filters: the sensor's update */
    {f_update}(s->d, {P}_N_D, {P}_P_SENSOR, {n['p_sensor']},
        {P}_RES_A * (double)counts[0], {P}_RES_U * (double)counts[1], 0.0, 0.0);
    if (!{f_dom}(s->d, 4, {P}_P_NF, {n['p_nf']})) {{
        return {prefix}_fault(s, {P}_STATUS_DOMAIN, out_volts);
    }}
    {f_nf}(s->d, 4, {P}_P_NF, {n['p_nf']}, s->z, 4);  /* eq. (7) */
    /* the command at the sample instant, and stage 1 of the first step */
    u = {law % ("t", "s->w", "s->k1")};
    if (!isfinite(u)) {{
        return {prefix}_fault(s, {P}_STATUS_NONFINITE, out_volts);
    }}
    for (i = 0; i < {P}_SUBSTEPS; i++) {{
        ti = t + i * h;
        if (i > 0) {{
            (void){law % ("ti", "s->w", "s->k1")};
        }}
        for (j = 0; j < {n_w}; j++) {{
            s->tmp[j] = s->w[j] + half * s->k1[j];
        }}
        (void){law % ("ti + half", "s->tmp", "s->k2")};
        for (j = 0; j < {n_w}; j++) {{
            s->tmp[j] = s->w[j] + half * s->k2[j];
        }}
        (void){law % ("ti + half", "s->tmp", "s->k3")};
        for (j = 0; j < {n_w}; j++) {{
            s->tmp[j] = s->w[j] + h * s->k3[j];
        }}
        (void){law % ("ti + h", "s->tmp", "s->k4")};
        for (j = 0; j < {n_w}; j++) {{
            s->w[j] = s->w[j] + sixth * ((s->k1[j] + 2.0 * s->k2[j]) + (2.0 * s->k3[j] + s->k4[j]));
            bad = bad || !isfinite(s->w[j]);
        }}
        if (bad) {{
            return {prefix}_fault(s, {P}_STATUS_NONFINITE, out_volts);
        }}
        st = {f_check}(s->w, {n_w}, {P}_P_CTRL, {n['p_ctrl']});
        if (st != 0) {{
            return {prefix}_fault(s, st, out_volts);
        }}
    }}
    /* volts through the nominal motor, the back-EMF compensated with the estimate */
    {f_volts}(u, s->d[{iv}], {P}_P_MOTOR, {n['p_motor']}, &v, &flag);
    (void)flag;
    s->u = u;
    s->volts = v;
    s->samples++;
    *out_volts = v;
    return {P}_STATUS_OK;
}}
"""
    head = ["/*", f" * {prefix}.c: a controller for a lab rig, in C99.", *_banner(
        parts, name, parts.plant), " *",
        " * The functions below are translations of the library's compiled hooks (each names",
        " * its Python original), the arrays the parts' packed parameters. Compile with any",
        " * C99 compiler and link with -lm; no -ffast-math (the translation keeps the",
        " * library's order of operations).", " */",
        f'#include "{prefix}.h"', "#include <math.h>", ""]
    defines = mod.defines_source()
    return "\n".join(head) + (defines + "\n\n" if defines else "") + "\n".join(consts) + \
        "\n\n" + C_HELPERS + "\n" + mod.source(roots) + "\n" + step


def _sil_main(prefix: str) -> str:
    return f"""/*
 * {prefix}_sil.c: the exported controller as a process, for a software-in-the-loop run or
 * a dry run. Reads one sample per line on stdin, "t count_a count_u", and answers
 * "volts u status" on stdout at once (flushed). Compile:
 *   cc -std=c99 -O2 {prefix}.c {prefix}_sil.c -lm -o {prefix}_sil
 */
#include <stdio.h>
#include "{prefix}.h"

int main(void) {{
    {prefix}_state s;
    char line[256];
    double t, volts;
    long counts[2];
    int st;
    {prefix}_init(&s);
    while (fgets(line, sizeof line, stdin) != NULL) {{
        if (sscanf(line, "%lf %ld %ld", &t, &counts[0], &counts[1]) != 3) {{
            fprintf(stderr, "{prefix}_sil: expected 't count_a count_u', got: %s", line);
            return 2;
        }}
        st = {prefix}_step(&s, t, counts, &volts);
        printf("%.17g %.17g %d\\n", volts, s.u, st);
        fflush(stdout);
    }}
    return 0;
}}
"""
