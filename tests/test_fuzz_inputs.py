"""Property-based robustness tests: random, often invalid, inputs.

Whatever goes in, only two things may come out of ptcoupling:
  * success, with all-finite results of the documented shapes, or
  * ptc.InputError / ptc.SingularSystemError.
Anything else (a pyo3 PanicException -- a BaseException --, SystemError,
TypeError, a bare ValueError, a stray numpy warning ...) is a failure.
The only warning allowed is ptc.ConvergenceWarning from method="neumann".
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import ptcoupling as ptc

# When a test fails, hypothesis's pytest plugin lazily imports libcst (to suggest a patch);
# that import emits a DeprecationWarning which the project's filterwarnings=error turns
# into a pytest INTERNALERROR hiding the falsifying example. Import it once here, quietly.
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    try:
        import hypothesis.extra._patching  # noqa: F401
    except Exception:  # pragma: no cover - optional dependency
        pass

SETTINGS = settings(max_examples=200, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.data_too_large])

DOCUMENTED = (ptc.InputError, ptc.SingularSystemError, ptc.DivergenceError, MemoryError)
METHODS = ("exact", "neumann", "second_order", "diagonal")


class Raised:
    def __init__(self, exc):
        self.exc = exc


def outcome(fn, allow_convergence_warning=False, label=None):
    """Run fn(); return its value or a Raised wrapper for documented errors.
    Fails the test on any other exception or any unexpected warning."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        try:
            value = fn()
        except DOCUMENTED as exc:
            msg = str(exc)
            assert msg.strip(), f"{type(exc).__name__} with an empty message"
            value = Raised(exc)
        except (KeyboardInterrupt, SystemExit, AssertionError):
            raise
        except BaseException as exc:  # PanicException derives from BaseException
            if type(exc).__module__.startswith(("_pytest", "pytest", "hypothesis")):
                raise
            pytest.fail(f"undocumented exception {type(exc).__module__}."
                        f"{type(exc).__qualname__}: {exc!r}", pytrace=True)
    if label is not None:
        event(f"{label}: " + (type(value.exc).__name__ if isinstance(value, Raised) else "ok"))
    stray = [w for w in rec
             if not (allow_convergence_warning
                     and issubclass(w.category, ptc.ConvergenceWarning))]
    assert not stray, "unexpected warnings: " + "; ".join(
        f"{w.category.__name__}: {w.message}" for w in stray)
    return value


def finite(a):
    a = np.asarray(a)
    return a.dtype != object and bool(np.all(np.isfinite(a)))


# --------------------------------------------------------------------------
# Building blocks: valid values and their corruptions
# --------------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")

GARBAGE = [
    "abc", b"\x00\x01", None, {}, (), [], object(),
    [[1.0, 2.0], [3.0]],                          # ragged
    [[[1.0]], [2.0, 3.0]],                        # ragged, nested
    np.array([1.0, None, "x"], dtype=object),
    np.empty((0,)), np.empty((0, 3)), np.empty((3, 0)),
    np.array(2 ** 70, dtype=object), [2 ** 70, -2 ** 70, 1],
    1e400, -1e400, NAN, INF, 2 ** 70, -(2 ** 70), 1 + 2j, True,
    np.array(["1", "2", "3"]), np.array(["a", "b", "c"]),
    np.array(["2020-01-01", "2020-01-02", "2020-01-03"], dtype="datetime64[D]"),
    np.zeros((2, 2, 2)),
]

garbage = st.sampled_from(range(len(GARBAGE))).map(lambda i: GARBAGE[i])
bad_scalar = st.sampled_from([NAN, INF, -INF, -1.0, -1e-300, 0.0, -0.0])
# finite values are kept moderate: a valid but absurd magnitude (1e300 m) may
# legitimately overflow, which is not what these tests are about
any_float = st.one_of(st.floats(-1e6, 1e6), st.sampled_from([NAN, INF, -INF]))
any_complex = st.one_of(st.complex_numbers(max_magnitude=1e6),
                        st.sampled_from([complex(NAN, 0), complex(0, INF), complex(-INF, 1)]))


@st.composite
def corrupt(draw, valid, nonneg=False):
    """Return valid (as array or list) most of the time, else a corruption."""
    valid = np.array(valid)
    if valid.dtype.kind not in "fc":
        valid = valid.astype(float)
    mode = draw(st.integers(0, 11))
    if mode <= 4:
        return valid if draw(st.booleans()) else valid.tolist()
    if mode == 5:  # one non-finite or negative element
        v = valid.copy().reshape(-1)
        if v.size == 0:
            return v
        v[draw(st.integers(0, v.size - 1))] = draw(bad_scalar)
        return v.reshape(valid.shape)
    if mode == 6:  # wrong shape
        v = valid.reshape(-1)
        choice = draw(st.integers(0, 4))
        if choice == 0:
            return v[:-1]
        if choice == 1:
            return np.concatenate([v, [1.0]])
        if choice == 2:
            return v[:, None]
        if choice == 3:
            return valid[None, ...]
        return v.reshape(1, -1) if v.size else v
    if mode == 7:  # wrong dtype
        choice = draw(st.integers(0, 4))
        if choice == 0:
            return valid.astype(complex) * (1 + 1j)
        if choice == 1:
            return valid.astype(object)
        if choice == 2:
            return valid.astype(str)
        if choice == 3:
            return valid.real.astype(np.float32)
        return np.round(valid.real).astype(np.int64)
    if mode == 8:  # random floats of the right shape
        vals = draw(st.lists(any_float, min_size=valid.size, max_size=valid.size))
        return np.array(vals, dtype=float).reshape(valid.shape)
    if mode == 9 and nonneg:
        return -valid
    return draw(garbage)


node_id = st.one_of(
    st.sampled_from([1, 2, 3, 4]),
    st.integers(-(2 ** 70), 2 ** 70),
    st.sampled_from([0, -1, 2 ** 31, 2 ** 32, 2 ** 63 - 1, 2 ** 63, 2 ** 64,
                     -(2 ** 63), -(2 ** 63) - 1, np.int64(2), np.uint64(2 ** 64 - 1),
                     np.int32(3), 1.0, 1.5, NAN, "1", None, True, (1,), [1, 2]]),
)

hashable_node_id = node_id.filter(lambda v: not isinstance(v, list))

component = st.one_of(st.integers(1, 6), st.integers(-3, 9),
                      st.sampled_from([2 ** 64, 1.0, 2.5, "1", None, np.int8(3)]))


def rotation(a, b, c):
    ca, sa, cb, sb, cc, sc = (math.cos(a), math.sin(a), math.cos(b),
                              math.sin(b), math.cos(c), math.sin(c))
    rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rx = np.array([[1, 0, 0], [0, cc, -sc], [0, sc, cc]])
    return rz @ ry @ rx


angles = st.tuples(*[st.floats(-math.pi, math.pi)] * 3)
pos_f = st.floats(1e-2, 1e4)
small = st.floats(-1.0, 1.0)


@st.composite
def axes_arg(draw):
    mode = draw(st.integers(0, 6))
    if mode == 0:
        return None
    r = rotation(*draw(angles))
    if mode <= 3:
        return r
    if mode == 4:  # left-handed
        return r @ np.diag([1.0, 1.0, -1.0])
    if mode == 5:  # scaled / perturbed
        return r * draw(st.floats(0.5, 2.0)) + draw(st.floats(-1e-3, 1e-3))
    return draw(corrupt(r))


@st.composite
def table_or(draw, array_strategy, ncols):
    """Sometimes wrap a value in a ptc.Table (which may itself be invalid)."""
    if draw(st.integers(0, 4)) != 0:
        return draw(array_strategy)
    k = draw(st.integers(0, 4))
    freqs = sorted(draw(st.lists(st.floats(0, 500), min_size=k, max_size=k, unique=True)))
    shape = (k,) if ncols is None else (k, ncols)
    vals = np.abs(draw(st.lists(st.floats(0, 1e6), min_size=int(np.prod(shape)),
                                max_size=int(np.prod(shape)))))
    vals = np.array(vals, dtype=float).reshape(shape)
    fr = draw(corrupt(freqs)) if draw(st.integers(0, 3)) == 0 else freqs
    vs = draw(corrupt(vals, nonneg=True)) if draw(st.integers(0, 3)) == 0 else vals
    t = outcome(lambda: ptc.Table(fr, vs))
    if isinstance(t, Raised):
        return draw(array_strategy)
    return t


@st.composite
def mount_args(draw, node_pool=(1, 2, 3)):
    pos = [draw(small) for _ in range(3)]
    k = [draw(st.floats(0, 1e7)) for _ in range(3)]
    c = [draw(st.floats(0, 1e4)) for _ in range(3)]
    return dict(
        position=draw(corrupt(pos)),
        stiffness=draw(table_or(corrupt(k, nonneg=True), 3)),
        damping=draw(table_or(corrupt(c, nonneg=True), 3)),
        loss_factor=draw(table_or(st.one_of(st.floats(0, 1), bad_scalar, garbage,
                                            any_float), None)),
        axes=draw(axes_arg()),
        node=draw(st.one_of(st.sampled_from(node_pool), node_id)),
    )


@st.composite
def powertrain_args(draw):
    m = draw(st.one_of(pos_f, pos_f, bad_scalar, garbage, any_float))
    cg = [draw(small) for _ in range(3)]
    r = rotation(*draw(angles))
    inertia = r @ np.diag([draw(st.floats(0.1, 100.0)) for _ in range(3)]) @ r.T
    inertia = 0.5 * (inertia + inertia.T)
    im = draw(st.integers(0, 6))
    if im == 4:
        inertia = inertia + np.triu(np.full((3, 3), draw(st.floats(-5, 5))), 1)
    elif im == 5:
        inertia = inertia - np.eye(3) * 200.0
    elif im == 6:
        inertia = draw(corrupt(inertia))
    return dict(mass=m, cg=draw(corrupt(cg)), inertia=inertia)


@st.composite
def basis_args(draw, nodes=(1, 2, 3, 4)):
    n = draw(st.integers(1, 5))
    N = 6 * len(nodes)
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    shapes = rng.standard_normal((N, n)) * draw(st.floats(1e-3, 0.5))
    freqs = np.sort(rng.uniform(0, 60, n))
    if draw(st.booleans()):
        freqs[0] = 0.0
    kw = dict(shapes=draw(corrupt(shapes)), frequencies=draw(corrupt(freqs, nonneg=True)))
    dm = draw(st.integers(0, 5))
    if dm == 0:
        kw["damping"] = draw(st.one_of(st.floats(0, 0.5), bad_scalar, garbage))
    elif dm == 1:
        kw["damping"] = draw(corrupt(rng.uniform(0, 0.1, n), nonneg=True))
    elif dm == 2:
        b = rng.standard_normal((n, n)) * 0.1
        kw["damping_matrix"] = draw(corrupt(b @ b.T + np.eye(n)))
        if draw(st.booleans()):
            kw["damping"] = 0.0
    elif dm == 3:
        kw["damping_matrix"] = np.eye(n) * 0.5
        kw["damping"] = draw(st.sampled_from([0.0, 0.02, [0.01] * n]))
    lab = draw(st.integers(0, 5))
    if lab <= 2:
        nodes_arg = list(nodes)
        if lab == 1:
            nodes_arg[draw(st.integers(0, len(nodes) - 1))] = draw(node_id)
        elif lab == 2:
            nodes_arg = draw(corrupt(np.array(nodes_arg)))
        kw["nodes"] = nodes_arg
    elif lab <= 4:
        dofs = [[nd, c] for nd in nodes for c in range(1, 7)]
        if lab == 4:
            i = draw(st.integers(0, len(dofs) - 1))
            dofs[i] = [draw(node_id), draw(component)]
        kw["dofs"] = dofs if draw(st.booleans()) else np.array(dofs, dtype=object)
    else:
        if draw(st.booleans()):
            kw["nodes"] = list(nodes)
            kw["dofs"] = [[nd, c] for nd in nodes for c in range(1, 7)]
    return kw


@st.composite
def clean_mount_args(draw, node_pool=(1, 2, 3, 4)):
    """A valid mount (random geometry, stiffness possibly zero, Table-valued)."""
    k = [draw(st.floats(0, 1e7)) for _ in range(3)]
    if draw(st.integers(0, 3)) == 0:
        k = ptc.Table([0.0, 100.0], [k, [draw(st.floats(0, 1e7)) for _ in range(3)]])
    return dict(position=[draw(small) for _ in range(3)], stiffness=k,
                damping=[draw(st.floats(0, 1e4)) for _ in range(3)],
                loss_factor=draw(st.floats(0, 1)),
                axes=None if draw(st.booleans()) else rotation(*draw(angles)),
                node=draw(st.sampled_from(node_pool)))


@st.composite
def clean_powertrain_args(draw):
    r = rotation(*draw(angles))
    inertia = r @ np.diag([draw(st.floats(0.1, 100.0)) for _ in range(3)]) @ r.T
    return dict(mass=draw(pos_f), cg=[draw(small) for _ in range(3)],
                inertia=0.5 * (inertia + inertia.T))


@st.composite
def clean_basis_args(draw, nodes=(1, 2, 3, 4)):
    n = draw(st.integers(1, 5))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    shapes = rng.standard_normal((6 * len(nodes), n)) * draw(st.floats(1e-3, 0.5))
    freqs = np.sort(rng.uniform(0, 60, n))
    if draw(st.booleans()):
        freqs[0] = 0.0
    kw = dict(shapes=shapes, frequencies=freqs)
    dm = draw(st.integers(0, 2))
    if dm == 1:
        kw["damping"] = rng.uniform(0, 0.1, n)
    elif dm == 2:
        b = rng.standard_normal((n, n)) * 0.1
        kw["damping_matrix"] = b @ b.T + np.eye(n)
    if draw(st.booleans()):
        kw["nodes"] = list(nodes)
    else:
        kw["dofs"] = [(nd, c) for nd in nodes for c in range(1, 7)]
    return kw


def mostly(clean, dirty):
    """clean 7 times out of 8, so that the whole pipeline is reached often."""
    return st.integers(0, 7).flatmap(lambda i: dirty if i == 0 else clean)


def check_mount(m):
    assert isinstance(m, ptc.Mount)
    k = m.complex_stiffness([0.0, 1.0, 100.0])
    k = np.asarray(k)
    assert k.shape == (3, 3, 3)
    assert finite(k)
    assert finite(m.position) and finite(m.axes)
    return m


def check_powertrain(p):
    mm = np.asarray(p.mass_matrix)
    assert mm.shape == (6, 6) and finite(mm)
    assert np.allclose(mm, mm.T)
    return p


def check_basis(b):
    # the API sheet names it modal_damping_matrix(); tolerate a property too
    beta = (b.modal_damping_matrix() if hasattr(b, "modal_damping_matrix")
            else b.damping_matrix)
    beta = np.asarray(beta)
    assert beta.shape == (b.n_modes, b.n_modes) and finite(beta)
    assert finite(b.shapes) and finite(b.frequencies) and finite(b.omega)
    return b


def n_outputs(kw):
    outs = kw.get("outputs", ())
    return 0 if outs is None else len(list(outs))


def check_response(r, method, F, n, k):
    assert r.powertrain.shape == (F, 6)
    assert r.modal.shape == (F, n)
    assert r.outputs.shape == (F, k)
    arrays = [r.powertrain, r.modal, r.outputs, r.mount_forces,
              r.mount_forces_local(), r.velocity, r.acceleration]
    if method == "neumann" and r.converged is not None and not np.all(r.converged):
        ok = np.asarray(r.converged, dtype=bool)
        arrays = [np.asarray(a)[ok] for a in arrays]  # diverged rows may overflow
    for a in arrays:
        assert finite(a), f"non-finite result from method={method!r}"
    assert finite(r.spectral_radius)
    return r


# --------------------------------------------------------------------------
# Constructors
# --------------------------------------------------------------------------


@SETTINGS
@given(freqs=st.one_of(corrupt([0.0, 10.0, 20.0]), garbage,
                       st.lists(st.floats(), max_size=5)),
       values=st.one_of(corrupt([1.0, 2.0, 3.0]), corrupt(np.ones((3, 3))), garbage,
                        st.lists(any_float, max_size=5)))
def test_fuzz_table(freqs, values):
    outcome(lambda: ptc.Table(freqs, values), label="table")


@SETTINGS
@given(kw=powertrain_args())
def test_fuzz_powertrain(kw):
    outcome(lambda: check_powertrain(ptc.Powertrain(**kw)), label="powertrain")


@SETTINGS
@given(kw=mount_args())
def test_fuzz_mount(kw):
    outcome(lambda: check_mount(ptc.Mount(**kw)), label="mount")


@SETTINGS
@given(kw=basis_args())
def test_fuzz_modal_basis(kw):
    def run():
        b = check_basis(ptc.ModalBasis(**kw))
        for nd in (1, 4, 99):
            try:
                b.row(nd, 3)
            except ptc.InputError:
                pass
            except ValueError:
                pass  # documented: row() raises ValueError if absent
        return b
    outcome(run, label="basis")


# --------------------------------------------------------------------------
# Whole pipeline
# --------------------------------------------------------------------------

VALID_PT = dict(mass=150.0, cg=[0.1, 0.0, 0.4],
                inertia=[[8.0, 0.5, 0.2], [0.5, 10.0, 0.3], [0.2, 0.3, 12.0]])


def valid_mounts():
    pos = [(0.5, 0.4, 0.3), (0.5, -0.4, 0.3), (-0.4, 0.0, 0.35)]
    return [ptc.Mount(p, [2e5, 3e5, 4e5], [100.0] * 3, 0.05, node=i + 1)
            for i, p in enumerate(pos)]


def valid_basis(n=4, full_beta=False, scale=0.05):
    rng = np.random.default_rng(7)
    shapes = rng.standard_normal((24, n)) * scale
    freqs = np.linspace(8.0, 40.0, n)
    if full_beta:
        b = rng.standard_normal((n, n)) * 0.3
        return ptc.ModalBasis(shapes, freqs, damping_matrix=b @ b.T + np.eye(n),
                              nodes=[1, 2, 3, 4])
    return ptc.ModalBasis(shapes, freqs, damping=0.03, nodes=[1, 2, 3, 4])


@st.composite
def frequencies_arg(draw):
    mode = draw(st.integers(0, 5))
    if mode <= 2:
        return draw(st.lists(st.floats(0.0, 200.0), min_size=1, max_size=6))
    if mode == 3:
        return draw(corrupt(draw(st.lists(st.floats(0.0, 200.0), min_size=1,
                                          max_size=6)), nonneg=True))
    if mode == 4:
        return draw(st.lists(any_float, min_size=0, max_size=4))
    return draw(st.one_of(garbage, st.floats(0.0, 200.0)))


def _nfreq(freqs):
    try:
        a = np.asarray(freqs, dtype=float)
    except Exception:
        return 1
    return a.shape[0] if a.ndim >= 1 else 1


@st.composite
def load_args(draw, F):
    kw = {}
    pl = draw(st.integers(0, 4))
    if pl == 1:
        kw["powertrain_load"] = draw(corrupt([0, 0, 0, 220.0, 0, 0]))
    elif pl == 2:
        v = np.ones((F, 6)) * draw(st.complex_numbers(max_magnitude=1e4))
        kw["powertrain_load"] = draw(corrupt(v)) if draw(st.booleans()) else v
    elif pl == 3:
        kw["powertrain_load"] = draw(st.one_of(garbage, st.lists(any_complex,
                                                                 max_size=7)))
    cl = draw(st.integers(0, 4))
    if cl == 1:
        kw["chassis_load"] = {(4, 3): draw(st.complex_numbers(max_magnitude=1e4))}
    elif cl == 2:
        key = (draw(hashable_node_id), draw(component))
        kw["chassis_load"] = {key: draw(st.one_of(any_complex, garbage,
                                                  corrupt(np.ones(F))))}
    elif cl == 3:
        kw["chassis_load"] = draw(st.one_of(garbage, st.dictionaries(
            st.one_of(st.tuples(hashable_node_id, component), st.text(max_size=3),
                      st.integers()),
            st.one_of(any_float, garbage), max_size=3)))
    out = draw(st.integers(0, 3))
    if out == 1:
        kw["outputs"] = [(4, 3), (1, 1), (2, 6)]
    elif out == 2:
        kw["outputs"] = draw(st.lists(st.tuples(node_id, component), max_size=4))
    elif out == 3:
        kw["outputs"] = draw(st.one_of(garbage, st.lists(st.one_of(node_id, garbage),
                                                         max_size=3)))
    meth = draw(st.integers(0, 5))
    if meth <= 3:
        kw["method"] = METHODS[meth]
    elif meth == 4:
        kw["method"] = draw(st.sampled_from(["", "EXACT", "Neumann", "foo", None, 3,
                                             b"exact", "second order"]))
    if draw(st.booleans()):
        kw["order"] = draw(st.one_of(st.integers(0, 30), st.integers(-5, -1),
                                     st.sampled_from([2 ** 64, 2 ** 70, 2.5, "2", NAN,
                                                      True, np.int64(3)])))
    return kw


@st.composite
def clean_load_args(draw, F):
    kw = {}
    if draw(st.booleans()):
        kw["powertrain_load"] = [draw(st.complex_numbers(max_magnitude=1e4))
                                 for _ in range(6)]
    if draw(st.booleans()):
        kw["chassis_load"] = {(draw(st.sampled_from([1, 2, 3, 4])), draw(st.integers(1, 6))):
                              draw(st.complex_numbers(max_magnitude=1e4))}
    if draw(st.booleans()):
        kw["outputs"] = draw(st.lists(st.tuples(st.sampled_from([1, 2, 3, 4]),
                                                st.integers(1, 6)), max_size=4))
    kw["method"] = draw(st.sampled_from(METHODS))
    if kw["method"] == "neumann" and draw(st.booleans()):
        kw["order"] = draw(st.integers(0, 20))
    return kw


clean_freqs = st.lists(st.floats(0.0, 200.0), min_size=1, max_size=6)


@SETTINGS
@given(freqs=frequencies_arg(), data=st.data(),
       full_beta=st.booleans(), n=st.integers(1, 6), scale=st.floats(1e-3, 0.3))
def test_fuzz_frequency_response(freqs, data, full_beta, n, scale):
    model = ptc.CoupledModel(ptc.Powertrain(**VALID_PT), valid_mounts(),
                             valid_basis(n, full_beta, scale))
    kw = data.draw(load_args(_nfreq(freqs)))
    method = kw.get("method", "exact")
    order = kw.get("order")
    if (method == "neumann" and isinstance(order, (int, np.integer))
            and not isinstance(order, bool) and order > 10_000):
        kw.pop("order")  # a valid but huge order would only test patience

    def run():
        r = model.frequency_response(freqs, **kw)
        F = len(np.asarray(r.frequencies).reshape(-1))
        return check_response(r, method, F, n, n_outputs(kw))

    outcome(run, allow_convergence_warning=(method == "neumann"), label="response")


@SETTINGS
@given(freqs=frequencies_arg(), f=st.one_of(st.floats(0, 200), bad_scalar, garbage,
                                            any_float),
       n=st.integers(1, 6), full_beta=st.booleans())
def test_fuzz_spectral_radius_and_coupling_matrix(freqs, f, n, full_beta):
    model = ptc.CoupledModel(ptc.Powertrain(**VALID_PT), valid_mounts(),
                             valid_basis(n, full_beta))

    def run_rho():
        rho = np.asarray(model.spectral_radius(freqs))
        assert finite(rho) and np.all(rho >= 0)

    def run_cm():
        cm = model.coupling_matrix(f)
        assert np.asarray(cm.D).shape == (6 + n, 6 + n)
        assert np.asarray(cm.A).shape == (6, n) and np.asarray(cm.B).shape == (n, 6)
        for a in (cm.D, cm.A, cm.B, cm.Zp, cm.Zc):
            assert finite(a)
        assert math.isfinite(cm.spectral_radius) and cm.spectral_radius >= 0

    outcome(run_rho, label="rho")
    outcome(run_cm, label="coupling_matrix")


@SETTINGS
@given(pt=mostly(clean_powertrain_args(), powertrain_args()),
       mounts=mostly(st.lists(mostly(clean_mount_args(),
                                     mount_args(node_pool=(1, 2, 3, 4))),
                              min_size=1, max_size=4), st.just([])),
       basis=mostly(clean_basis_args(), basis_args()),
       freqs=mostly(clean_freqs, frequencies_arg()), data=st.data())
def test_fuzz_full_pipeline(pt, mounts, basis, freqs, data):
    """Random pieces all the way down; whatever survives construction is run."""
    p = outcome(lambda: ptc.Powertrain(**pt), label="powertrain")
    ms = [outcome(lambda kw=kw: ptc.Mount(**kw), label="mount") for kw in mounts]
    b = outcome(lambda: ptc.ModalBasis(**basis), label="basis")
    if isinstance(p, Raised) or isinstance(b, Raised) or any(isinstance(m, Raised)
                                                             for m in ms):
        return
    model = outcome(lambda: ptc.CoupledModel(p, ms, b), label="model")
    if isinstance(model, Raised):
        return
    n = b.n_modes
    F = _nfreq(freqs)
    kw = data.draw(mostly(clean_load_args(F), load_args(F)))
    method = kw.get("method", "exact")
    order = kw.get("order")
    if (method == "neumann" and isinstance(order, (int, np.integer))
            and not isinstance(order, bool) and order > 10_000):
        kw.pop("order")

    def run():
        r = model.frequency_response(freqs, **kw)
        F = len(np.asarray(r.frequencies).reshape(-1))
        return check_response(r, method, F, n, n_outputs(kw))

    outcome(run, allow_convergence_warning=(method == "neumann"), label="response")
    outcome(lambda: np.asarray(model.spectral_radius(freqs)), label="rho")


@SETTINGS
@given(obj=st.sampled_from(["powertrain", "mounts", "chassis", "mount_item"]),
       junk=garbage)
def test_fuzz_wrong_object_types(obj, junk):
    """Non-array arguments of the wrong kind: a TypeError is the Python
    convention here and is tolerated; a panic/SystemError is not."""
    args = dict(powertrain=ptc.Powertrain(**VALID_PT), mounts=valid_mounts(),
                chassis=valid_basis())
    if obj == "mount_item":
        args["mounts"] = args["mounts"][:2] + [junk]
    else:
        args[obj] = junk

    def run():
        try:
            return ptc.CoupledModel(args["powertrain"], args["mounts"], args["chassis"])
        except TypeError:
            return None
    outcome(run)
