"""No NaN, no Inf: hypothesis batches of random lights, materials and points, about a third of
them on a degenerate point of the equation (a zero normal, a light on the vertex, n·h = 0 with
shininess 0, n·L = 0, a spot aimed straight at the vertex or with the vertex on its cone's edge,
a local viewer at the vertex, a light along the view axis). `phongfit.shade` (float32, as users
run it) gives finite values, a finite Jacobian (jacfwd) with respect to every input, and the GL
value: that of an independent float64 NumPy evaluation of GL's equation, which, where a rounding
can flip one of GL's comparisons (n·L > 0, s > cos(cutoff), n·h > 0, L + v = 0), gives the range
of values both outcomes allow.

Conventions where GL divides by zero: a zero vector normalises to zero, and an attenuation
1/(k0 + k1·d + k2·d²) with a zero denominator is 0."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import COUNTED
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

import phongfit

# (kind, local viewer, specular): each kind with each viewer and each specular model, and every
# pairing of viewer and specular model at least once (one compile each)
STRUCTURES = [
    ("directional", False, "blinn"),
    ("directional", True, "phong"),
    ("point", False, "phong"),
    ("point", True, "blinn"),
    ("spot", False, "blinn"),
    ("spot", True, "phong"),
    ("directional spot", True, "blinn"),
]
BATCH, EXAMPLES = 64, 7
DEGENERACIES = [
    "none",
    "zero_normal",
    "light_on_vertex",
    "n_dot_h_zero_shininess_0",
    "n_dot_L_zero",
    "spot_at_vertex",
    "spot_cone_edge",
    "vertex_at_viewer",
    "light_along_view_axis",
]

# one row per case: where each input lives, and its range
FIELDS = {
    "vertex": (3, -3.0, 3.0),
    "normal": (3, -1.0, 1.0),
    "position": (3, -5.0, 5.0),
    "spot_direction": (3, -1.0, 1.0),
    "spot_cutoff": (1, 0.0, 90.0),
    "spot_exponent": (1, 0.0, 128.0),
    "attenuation": (3, 0.0, 2.0),
    "light_ambient": (3, 0.0, 1.5),
    "light_diffuse": (3, 0.0, 1.5),
    "light_specular": (3, 0.0, 1.5),
    "ambient": (3, 0.0, 1.0),
    "diffuse": (3, 0.0, 1.0),
    "specular": (3, 0.0, 1.0),
    "emission": (3, 0.0, 1.0),
    "shininess": (1, 0.0, 128.0),
    "back_ambient": (3, 0.0, 1.0),
    "back_diffuse": (3, 0.0, 1.0),
    "back_specular": (3, 0.0, 1.0),
    "back_emission": (3, 0.0, 1.0),
    "back_shininess": (1, 0.0, 128.0),
    "model_ambient": (3, 0.0, 1.0),
}
OFFSETS = dict(zip(FIELDS, np.cumsum([0] + [n for n, _, _ in FIELDS.values()])))
WIDTH = sum(n for n, _, _ in FIELDS.values())


def field(row, name):
    n = FIELDS[name][0]
    return row[..., OFFSETS[name] : OFFSETS[name] + n] if n > 1 else row[..., OFFSETS[name]]


def _unit(v):
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > 0)


def _perpendicular(v, aux, length):
    """A vector ⟂ v of `length` (v × aux, or any ⟂ vector if that vanishes)."""
    w = np.cross(v, aux)
    w = np.where(np.linalg.norm(w, axis=1, keepdims=True) > 1e-6, w, np.cross(v + [0.3, 0.1, 0.0], [0.0, 0.0, 1.0]))
    return _unit(w) * length[:, None]


def make_cases(raw, codes, aux, kind, local_viewer):
    """Rows of inputs from hypothesis' raw numbers in [−1, 1] (on a 1e-3 grid, so that degenerate
    cases are the constructed ones, not float32 underflow), with `codes` choosing degeneracies."""
    directional = kind.startswith("directional")
    r = (np.clip(raw, -1.0, 1.0) + 1.0) / 2.0
    columns = [np.round(lo + (hi - lo) * r[:, OFFSETS[k] : OFFSETS[k] + n], 3) for k, (n, lo, hi) in FIELDS.items()]
    rows = np.concatenate(columns, axis=1)
    get = functools.partial(field, rows)
    vertex, normal, position, spot = get("vertex"), get("normal"), get("position"), get("spot_direction")
    # no longer than 1 (GL_NORMALIZE's, or shrunk by a scale): Phong's v·r grows as |n|², and
    # (v·r)^128 of a normal 1.5 long overflows float32 in phongfit as in GL
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1.0)
    view = np.array([0.0, 0.0, 1.0])

    def is_(name):
        return codes == DEGENERACIES.index(name)

    normal[is_("zero_normal")] = 0.0
    if directional:
        position[is_("light_on_vertex")] = 0.0  # no direction at all
    else:
        vertex[is_("light_on_vertex")] = position[is_("light_on_vertex")]
    vertex[is_("vertex_at_viewer")] = 0.0
    sign = np.where(aux[:, 0] > 0, 1.0, -1.0)[:, None]
    axis = is_("light_along_view_axis")
    if directional:
        position[axis] = sign[axis] * np.linalg.norm(position[axis], axis=1, keepdims=True) * view
    elif local_viewer:
        position[axis] = vertex[axis] * (1.0 + 0.5 * sign[axis])  # on the line from the eye through the vertex
    else:
        position[axis] = vertex[axis] + 3.0 * sign[axis] * view
    L = _unit(position) if directional else _unit(position - vertex)
    viewer = -_unit(vertex) if local_viewer else np.broadcast_to(view, vertex.shape)
    zero = is_("n_dot_h_zero_shininess_0")
    normal[zero] = _perpendicular(L[zero] + viewer[zero], aux[zero], np.linalg.norm(normal[zero], axis=1))
    rows[zero, OFFSETS["shininess"]] = rows[zero, OFFSETS["back_shininess"]] = 0.0
    grazing = is_("n_dot_L_zero")
    normal[grazing] = _perpendicular(L[grazing], aux[grazing], np.linalg.norm(normal[grazing], axis=1))
    spot[is_("spot_at_vertex")] = -L[is_("spot_at_vertex")]
    edge = is_("spot_cone_edge")
    s = np.sum(-L[edge] * _unit(spot[edge]), axis=1)
    spot[edge] *= np.where(s < 0, -1.0, 1.0)[:, None]
    rows[edge, OFFSETS["spot_cutoff"]] = np.degrees(np.arccos(np.clip(np.abs(s), 0.0, 1.0)))
    for name, value in (("vertex", vertex), ("normal", normal), ("position", position), ("spot_direction", spot)):
        rows[:, OFFSETS[name] : OFFSETS[name] + 3] = value
    return rows.astype(np.float32)


def _modules(row, kind, local_viewer, specular):
    get = functools.partial(field, row)
    one = jnp.ones((1,), row.dtype)
    directional, spot = kind.startswith("directional"), kind.endswith("spot")
    k0, k1, k2 = get("attenuation")
    light = phongfit.Light(
        position=get("position"),
        ambient=jnp.concatenate([get("light_ambient"), one]),
        diffuse=jnp.concatenate([get("light_diffuse"), one]),
        specular=jnp.concatenate([get("light_specular"), one]),
        spot_direction=get("spot_direction"),
        spot_cutoff=get("spot_cutoff") if spot else jnp.asarray(180.0, row.dtype),
        spot_exponent=get("spot_exponent"),
        constant_attenuation=k0,
        linear_attenuation=k1,
        quadratic_attenuation=k2,
        model_matrix=jnp.eye(4, dtype=row.dtype),
        index=0,
        frame="eye",
        enabled=True,
        w=0.0 if directional else 1.0,
    )

    def material(prefix):
        return phongfit.Material(
            *(jnp.concatenate([get(prefix + key), one]) for key in ("ambient", "diffuse", "specular", "emission")),
            get(prefix + "shininess"),
        )

    model = phongfit.LightModel(jnp.concatenate([get("model_ambient"), one]), local_viewer, True, specular)
    return model, light, material(""), material("back_")


def _shade(row, structure):
    model, light, front, back = _modules(row, *structure)
    points = phongfit.ShadingPoints(field(row, "vertex")[None], field(row, "normal")[None])
    colours = phongfit.shade(model, [light], front, back, points)
    return jnp.concatenate([colours[0][0], colours[1][0]])


@functools.cache
def evaluator(structure):
    """Values (B, 8) and their Jacobian (B, 8, WIDTH) with respect to every input, by jacfwd."""
    shade = functools.partial(_shade, structure=structure)
    return jax.jit(jax.vmap(lambda row: (shade(row), jax.jacfwd(shade)(row))))


def reference(rows, kind, local_viewer, specular, delta=1e-4):
    """(low, high) of GL's RGBA, front then back, in float64: equal except where a comparison of
    GL's lies within `delta` of flipping."""
    rows = rows.astype(np.float64)
    get = functools.partial(field, rows)
    directional, spot = kind.startswith("directional"), kind.endswith("spot")
    vertex, position = get("vertex"), get("position")
    if directional:
        L, att = _unit(position), np.ones(len(rows))
    else:
        to = position - vertex
        d = np.linalg.norm(to, axis=1)
        L = _unit(to)
        k0, k1, k2 = get("attenuation").T
        den = k0 + k1 * d + k2 * d * d
        att = np.divide(1.0, den, out=np.zeros_like(den), where=den != 0)
    factor = [att, att]
    if spot:
        s = np.sum(-L * _unit(get("spot_direction")), axis=1)
        cos_cut = np.maximum(np.cos(np.radians(get("spot_cutoff"))), 0.0)
        inside = np.where(s > cos_cut, np.maximum(s, 0.0) ** get("spot_exponent"), 0.0)
        near = np.abs(s - cos_cut) < delta
        edge_value = np.maximum(s, 0.0) ** get("spot_exponent")
        factor = [att * np.where(near, 0.0, inside), att * np.where(near, np.maximum(inside, edge_value), inside)]
    viewer = -_unit(vertex) if local_viewer else np.broadcast_to([0.0, 0.0, 1.0], vertex.shape)
    # Mesa's vertex program: with no side's shininess non-zero it has no power, and a light it
    # attenuates (a spot, or positional with k != (1, 0, 0)) then gets LIT on (n·L, n·L, n·L, n·L)
    powerless = (get("shininess") == 0) & (get("back_shininess") == 0)
    attenuated = spot | (not directional) & np.any(get("attenuation") != [1.0, 0.0, 0.0], axis=1)
    out = [[], []]
    for sign, prefix in ((1.0, ""), (-1.0, "back_")):
        n = sign * get("normal")
        nl = np.sum(n * L, axis=1)
        shininess = get(prefix + "shininess")
        if specular == "blinn":
            cosine = np.sum(n * _unit(L + viewer), axis=1)
            no_half = np.linalg.norm(L + viewer, axis=1) < delta
        else:
            cosine = np.sum(viewer * (2 * nl[:, None] * n - L), axis=1)
            no_half = np.zeros(len(rows), bool)
        powered = np.where(cosine > 0, np.maximum(cosine, 0.0) ** shininess, 0.0)
        without_power = np.where(attenuated, np.maximum(nl, 1e-300) ** nl, 1.0)
        lobe = np.where(powerless, without_power, powered)
        unsure_lobe = ~powerless & (no_half | (np.abs(cosine) < 1e-3))
        most = np.maximum(np.linalg.norm(n, axis=1), 1.0) ** shininess
        lobes = [np.where(unsure_lobe, 0.0, lobe), np.where(unsure_lobe, np.maximum(lobe, most), lobe)]
        unsure_lit = np.abs(nl) < delta
        lit = [np.where(unsure_lit, 0.0, nl > 0), np.where(unsure_lit, 1.0, nl > 0)]
        base = get(prefix + "emission") + get(prefix + "ambient") * get("model_ambient")
        for bound in (0, 1):
            terms = (
                get(prefix + "ambient") * get("light_ambient")
                + np.maximum(nl, 0.0)[:, None] * get(prefix + "diffuse") * get("light_diffuse")
                + (lit[bound] * lobes[bound])[:, None] * get(prefix + "specular") * get("light_specular")
            )
            rgb = np.clip(base + factor[bound][:, None] * terms, 0.0, 1.0)
            out[bound].append(np.concatenate([rgb, np.ones((len(rows), 1))], axis=1))
    return np.concatenate(out[0], axis=1), np.concatenate(out[1], axis=1)


TALLY = {"cases": 0, "finite": 0, "gl_value": 0, "degenerate": 0}


@pytest.fixture(autouse=True)
def summary():
    """The running tally after each test: the last one printed is the file's count."""
    yield
    if TALLY["cases"]:
        print(
            f"{COUNTED}finite values and gradients: {TALLY['cases']} cases "
            f"({TALLY['degenerate']} on a degenerate point), "
            f"{TALLY['finite']} with finite values and gradients, {TALLY['gl_value']} equal to GL's"
        )


unit_numbers = st.floats(-1.2, 1.2, allow_nan=False)


@pytest.mark.parametrize(
    "structure", STRUCTURES, ids=lambda s: f"{s[0].replace(' ', '_')}-{'local' if s[1] else 'infinite'}-{s[2]}"
)
@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    special=arrays(np.float64, (BATCH, WIDTH), elements=unit_numbers, fill=st.just(np.nan)),
    codes=arrays(np.int64, BATCH, elements=st.integers(0, 2 * len(DEGENERACIES) - 1)),
)
def test_values_and_gradients_are_finite_and_gl(structure, seed, special, codes):
    """Inputs uniform at random from `seed`, but where hypothesis chose a value (its bounds,
    which clip to the ends of each range: shininess 0 and 128, cutoff 0 and 90, ...)."""
    rng = np.random.default_rng(seed)
    raw = np.where(np.isnan(special), rng.uniform(-1.0, 1.0, special.shape), special)
    aux = rng.uniform(-1.0, 1.0, (BATCH, 3))
    codes = np.where(codes < len(DEGENERACIES), codes, 0)  # about half the cases generic
    rows = make_cases(raw, codes, aux, structure[0], structure[1])
    values, jacobian = (np.asarray(a) for a in evaluator(structure)(rows))
    TALLY["cases"] += BATCH
    TALLY["degenerate"] += int(np.sum(codes > 0))
    finite = np.isfinite(values).all(1) & np.isfinite(jacobian).all((1, 2))
    assert finite.all(), f"not finite: {[DEGENERACIES[c] for c in codes[~finite]]}\n{rows[~finite]}"
    TALLY["finite"] += BATCH
    low, high = reference(rows, *structure)
    tolerance = 1e-4
    ok = np.all((values >= low - tolerance) & (values <= high + tolerance), axis=1)
    bad = np.flatnonzero(~ok)
    assert ok.all(), (
        f"{[DEGENERACIES[c] for c in codes[bad]]}: phongfit {values[bad]}, GL in [{low[bad]}, {high[bad]}]; "
        f"inputs {rows[bad].tolist()}"
    )
    TALLY["gl_value"] += BATCH
