"""The learner: Lipschitz bound by construction and by exact check, three evaluators of one
function, deterministic training, the dataset and model file formats with their errors,
the uniform error bound against analytic values and brute force, the command, and the
cached ``good`` model's acceptance numbers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from decm_mj.commands.train import train_command
from decm_mj.dynamics.disturbance import true_disturbance
from decm_mj.learning import (
    LEARNING_CASES,
    Dataset,
    DatasetColumnsError,
    DatasetError,
    DatasetMissingError,
    ExportedMLP,
    LearnedModelError,
    ModelArtifactMissingError,
    load_learned_model,
)
from decm_mj.learning.dataset import grid_states, true_label_dataset
from decm_mj.learning.domain import LEARNING_DOMAIN, sample_domain_states, select_inputs
from decm_mj.learning.network import (
    SNMLP,
    ArchitectureError,
    LipschitzBoundError,
    NetworkConfig,
    softplus,
)
from decm_mj.learning.recipes import RECIPES, held_out_rmse
from decm_mj.learning.train import TrainingConfig, train_network
from decm_mj.learning.ueb import (
    cone_field_value,
    grid_covering_radius,
    sup_cone_field,
    sup_norm_bound,
    uniform_error_bound,
)
from decm_mj.params import Box, DisturbanceBounds

TINY = NetworkConfig(hidden=(8, 8, 8, 8), activation="tanh", lipschitz=4.0)
QUICK = TrainingConfig(max_epochs=4, batch_size=64, patience=10, progress=False)


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(11)


@pytest.fixture(scope="module")
def small_data():
    x = sample_domain_states(1500, np.random.default_rng(3))
    return x, true_disturbance(x)


@pytest.fixture(scope="module")
def trained(small_data):
    x, d = small_data
    return train_network(select_inputs(x), d, TINY, QUICK)


# ----- network: the Lipschitz bound ---------------------------------------------------

@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "4", True])
def test_nonpositive_or_invalid_lipschitz_bound_is_refused(bad):
    with pytest.raises(LipschitzBoundError, match="Lipschitz bound L"):
        NetworkConfig(lipschitz=bad)


def test_bad_architecture_is_refused():
    with pytest.raises(ArchitectureError, match="hidden widths"):
        NetworkConfig(hidden=(8, 0, 8))
    with pytest.raises(ArchitectureError, match="activation"):
        NetworkConfig(activation="relu6")
    with pytest.raises(ArchitectureError, match="input_scale"):
        NetworkConfig(input_scale=(1.0, 1.0, 0.0, 1.0))


def test_layer_budgets_multiply_to_L():
    c = NetworkConfig(hidden=(16, 16, 16, 16), lipschitz=4.0)
    assert c.n_linear == 5
    assert c.layer_bound ** c.n_linear == pytest.approx(4.0, rel=1e-14)


def test_power_iteration_underestimates_and_finalize_corrects_exactly():
    """u^T A v <= sigma_max for unit u, v: with one power step the normalized weights have
    norm >= their budget; after finalize the exact product of norms is <= L (and = L up to
    the 1e-12 margin, since spectral normalization makes every layer's norm equal its budget)."""
    cfg = NetworkConfig(hidden=(32, 32, 16, 8), activation="tanh", lipschitz=3.0,
                        sigma="power")
    net = SNMLP(cfg, seed=5, warm_up_steps=1)      # one step: the estimates are poor on purpose
    net.eval()
    with torch.no_grad():
        before = [float(torch.linalg.matrix_norm(layer.weight(), 2)) for layer in net.layers]
    assert all(n >= cfg.layer_bound * (1 - 1e-6) for n in before)
    assert max(before) > cfg.layer_bound * 1.01        # the estimate was visibly low
    norms = net.finalize()
    assert all(n <= cfg.layer_bound for n in norms)
    model = ExportedMLP.from_network(net)
    assert model.lipschitz_bound() <= cfg.lipschitz
    assert model.lipschitz_bound() == pytest.approx(cfg.lipschitz, rel=1e-9)


def test_input_scaling_is_part_of_the_bounded_operator(rng):
    """With a tiny input scale (inputs multiplied by 100 before the first parameter) the
    physical-unit Jacobian still stays below L: the normalization acts on V diag(1/s)."""
    cfg = NetworkConfig(hidden=(16, 16, 16, 16), activation="tanh", lipschitz=2.0,
                        input_scale=(0.01, 1.0, 0.02, 5.0))
    net = SNMLP(cfg, seed=1, warm_up_steps=3)
    net.finalize()
    model = ExportedMLP.from_network(net)
    assert np.linalg.norm(model.weights[0], 2) <= cfg.layer_bound
    z = torch.tensor(rng.uniform(LEARNING_DOMAIN.lo, LEARNING_DOMAIN.hi, (300, 4)),
                     requires_grad=True)
    jac = torch.autograd.functional.jacobian(lambda v: net(v).sum(0), z)  # (2, 300, 4)
    jn = np.linalg.norm(jac.detach().numpy().transpose(1, 0, 2), ord=2, axis=(1, 2))
    assert jn.max() <= cfg.lipschitz
    a, b = z.detach().numpy(), rng.uniform(LEARNING_DOMAIN.lo, LEARNING_DOMAIN.hi, (300, 4))
    ratio = (np.linalg.norm(model.from_inputs(a) - model.from_inputs(b), axis=1)
             / np.linalg.norm(a - b, axis=1))
    assert ratio.max() <= cfg.lipschitz


def test_softplus_is_the_exact_formula():
    x = torch.linspace(-50, 50, 2001, dtype=torch.float64)
    ref = torch.log1p(torch.exp(x))            # no overflow in float64 for |x| <= 50
    assert torch.all(torch.abs(softplus(x) - ref) <= 1e-15 * ref)
    assert torch.isfinite(softplus(torch.tensor([1e4], dtype=torch.float64))).all()


def test_trained_models_pass_the_lipschitz_check(trained):
    assert trained.model.lipschitz_bound() <= TINY.lipschitz
    assert trained.network.finalized


# ----- three implementations of one function ------------------------------------------

def test_torch_numpy_numba_and_casadi_agree(trained, rng):
    import casadi as ca

    x = np.concatenate([sample_domain_states(50, rng), rng.normal(0, 20, (10, 6))])
    with torch.no_grad():
        ref = trained.network(torch.tensor(select_inputs(x), dtype=torch.float64)).numpy()
    model = trained.model
    np.testing.assert_allclose(model(x), ref, rtol=0, atol=1e-9)
    numba_out = np.stack([model.evaluate_one(xi) for xi in x])
    np.testing.assert_allclose(numba_out, ref, rtol=0, atol=1e-9)
    fn = model.casadi_function()
    sx = ca.SX.sym("x", 6)
    fs = ca.Function("f", [sx], [model.casadi_expression(sx)])
    for xi, r in zip(x[:20], ref[:20], strict=True):
        np.testing.assert_allclose(np.array(fn(xi)).ravel(), r, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(fs(xi)).ravel(), r, rtol=0, atol=1e-9)


def test_softplus_export_agrees_too(rng):
    cfg = NetworkConfig(hidden=(8, 8, 8, 8), activation="softplus", lipschitz=50.0)
    net = SNMLP(cfg, seed=2)
    net.finalize()
    model = ExportedMLP.from_network(net)
    x = rng.normal(0, 30, (40, 6))        # large inputs: the linear branch of softplus
    with torch.no_grad():
        ref = net(torch.tensor(select_inputs(x))).numpy()
    np.testing.assert_allclose(model(x), ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.stack([model.evaluate_one(v) for v in x]), ref, atol=1e-9)
    fn = model.casadi_function()
    np.testing.assert_allclose(np.array(fn(x[0])).ravel(), ref[0], atol=1e-9)


def test_batch_shapes_and_bad_shapes(trained):
    model = trained.model
    assert model(np.zeros((3, 5, 6))).shape == (3, 5, 2)
    assert model(np.zeros(6)).shape == (2,)
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        model(np.zeros((3, 4)))


def test_zero_model():
    zero = load_learned_model("none")
    assert np.all(zero(np.ones((4, 6))) == 0) and zero(np.ones((4, 6))).shape == (4, 2)
    assert np.all(zero.evaluate_one(np.ones(6)) == 0)
    assert zero.lipschitz_bound() == 0.0


# ----- training --------------------------------------------------------------------------

def test_training_is_deterministic_under_a_seed(small_data):
    x, d = small_data
    z = select_inputs(x)
    a = train_network(z, d, TINY, QUICK).model
    b = train_network(z, d, TINY, QUICK).model
    c = train_network(z, d, TINY, TrainingConfig(**{**QUICK.to_dict(), "seed": 1})).model
    for wa, wb in zip(a.weights, b.weights, strict=True):
        assert np.array_equal(wa, wb)
    assert not np.array_equal(a.weights[1], c.weights[1])


def test_training_learns_and_restores_the_best_epoch(trained, small_data):
    x, d = small_data
    hist = trained.history
    assert hist["validation_mse"][trained.best_epoch] == min(hist["validation_mse"])
    # the exported float64 model reproduces the restored state's validation error
    from decm_mj.learning.train import split_indices
    _, va = split_indices(len(x), QUICK.validation_fraction, QUICK.seed)
    mse = float(((trained.model(x[va]) - d[va]) ** 2).mean())
    assert mse == pytest.approx(trained.best_validation_mse, rel=1e-4)
    assert mse < float((d[va] ** 2).mean())     # better than the zero model


def test_early_stopping_on_unlearnable_labels(rng):
    z = rng.uniform(LEARNING_DOMAIN.lo, LEARNING_DOMAIN.hi, (400, 4))
    noise = rng.normal(size=(400, 2))
    cfg = TrainingConfig(max_epochs=200, batch_size=32, patience=3, lr_patience=100,
                         progress=False)
    res = train_network(z, noise, TINY, cfg)
    assert res.stopped_early and res.epochs_run < 200
    assert res.epochs_run == res.best_epoch + 1 + cfg.patience


def test_training_input_errors():
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        train_network(np.zeros((10, 6)), np.zeros((10, 2)), TINY, QUICK)
    with pytest.raises(ValueError, match="non-finite"):
        train_network(np.full((10, 4), np.nan), np.zeros((10, 2)), TINY, QUICK)
    with pytest.raises(ValueError, match="threads"):
        TrainingConfig(threads=8)


# ----- model file format ---------------------------------------------------------------

def test_model_roundtrip(tmp_path, trained, rng):
    path = trained.model.save(tmp_path / "m.npz")
    back = ExportedMLP.load(path)
    x = sample_domain_states(20, rng)
    assert np.array_equal(back(x), trained.model(x))
    assert back.fingerprint() == trained.model.fingerprint()
    assert back.meta["architecture"]["layer_sizes"] == [4, 8, 8, 8, 8, 2]


def test_model_file_errors(tmp_path, trained):
    with pytest.raises(ModelArtifactMissingError, match="decm-mj train --model good"):
        ExportedMLP.load(tmp_path / "absent.npz", regenerate_hint="decm-mj train --model good")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(LearnedModelError, match="corrupt"):
        ExportedMLP.load(junk)
    other = tmp_path / "metric_like.npz"
    np.savez(other, coeffs=np.zeros((3, 6, 6)), meta=np.array(json.dumps({"rate": 0.8})))
    with pytest.raises(LearnedModelError, match="format"):
        ExportedMLP.load(other)
    # weights of one architecture under the record of another
    good = trained.model.save(tmp_path / "m.npz")
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta["architecture"]["layer_sizes"] = [4, 16, 16, 16, 16, 2]
    bad = tmp_path / "bad_arch.npz"
    np.savez(bad, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(LearnedModelError, match="layer 0 has weight"):
        ExportedMLP.load(bad)
    with pytest.raises(LearnedModelError, match="expected"):
        ExportedMLP.load(good, expected_architecture={"layer_sizes": [4, 64, 64, 64, 16, 2]})


def test_load_learned_model_names(tmp_path, trained):
    with pytest.raises(ValueError, match="none, poor, moderate, good"):
        load_learned_model("excellent")
    assert LEARNING_CASES == ("none", "poor", "moderate", "good")
    with pytest.raises(ModelArtifactMissingError, match="decm-mj train --model poor"):
        load_learned_model("poor", path=tmp_path / "nothing.npz")
    # a file whose weights break its own Lipschitz record is refused
    meta = {**trained.model.meta, "name": "poor", "lipschitz": {"setting": 1.0}}
    path = ExportedMLP(trained.model.weights, trained.model.biases, "tanh", meta).save(
        tmp_path / "poor.npz")
    with pytest.raises(LearnedModelError, match="exceeds its Lipschitz bound"):
        load_learned_model("poor", path=path)
    with pytest.raises(LearnedModelError, match="holds model 'poor'"):
        load_learned_model("good", path=path)


# ----- dataset -------------------------------------------------------------------------

def _estimated_dataset(rng, n=600, flights=3, eeb=0.1):
    x = sample_domain_states(n, rng)
    d = true_disturbance(x)
    labels = d + rng.uniform(-0.05, 0.05, d.shape)
    group = np.repeat(np.arange(flights), n // flights)
    return Dataset(x, labels, "estimated", d_true=d, group=group, label_error_bound=eeb,
                   provenance={"tasks": ["explore1", "explore2", "explore3"], "seed": 0})


def test_dataset_roundtrip(tmp_path, rng):
    ds = _estimated_dataset(rng)
    back = Dataset.load(ds.save(tmp_path / "d.npz"))
    for name in ("x", "labels", "d_true", "group"):
        assert np.array_equal(getattr(back, name), getattr(ds, name))
    assert back.label_kind == "estimated" and back.label_error_bound == 0.1
    assert back.provenance["tasks"][0] == "explore1"
    assert len(back.groups([1])) == 200


def test_dataset_errors(tmp_path, rng):
    with pytest.raises(DatasetError, match="empty"):
        Dataset(np.zeros((0, 6)), np.zeros((0, 2)), "true")
    with pytest.raises(DatasetColumnsError, match="columns"):
        Dataset(np.zeros((5, 4)), np.zeros((5, 2)), "true")
    with pytest.raises(DatasetColumnsError, match="labels"):
        Dataset(np.zeros((5, 6)), np.zeros((5, 3)), "true")
    with pytest.raises(DatasetError, match="non-finite"):
        Dataset(np.full((5, 6), np.inf), np.zeros((5, 2)), "true")
    with pytest.raises(DatasetError, match="label kind"):
        Dataset(np.zeros((5, 6)), np.zeros((5, 2)), "guessed")
    with pytest.raises(DatasetMissingError):
        Dataset.load(tmp_path / "absent.npz")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(DatasetError, match="empty"):
        Dataset.load(tmp_path / "empty.npz")
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(DatasetError, match="corrupt"):
        Dataset.load(tmp_path / "corrupt.npz")
    # columns in another order than the learner's
    path = _estimated_dataset(rng).save(tmp_path / "d.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta["columns"]["x"] = ["p_x", "p_z", "v_x", "v_z", "phi", "phidot"]
    np.savez(tmp_path / "cols.npz", meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(DatasetColumnsError, match="learner expects"):
        Dataset.load(tmp_path / "cols.npz")
    np.savez(tmp_path / "plain.npz", x=np.zeros((3, 6)), labels=np.zeros((3, 2)))
    with pytest.raises(DatasetError, match="format"):
        Dataset.load(tmp_path / "plain.npz")


def test_grid_states_cover_the_domain_with_the_requested_spacing(rng):
    x = grid_states(0.5, rng)
    z = select_inputs(x)
    assert len(x) == 21 * 21 * 9 * 5
    assert LEARNING_DOMAIN.contains(z).all()
    for j in range(4):
        vals = np.unique(z[:, j])
        assert vals[0] == LEARNING_DOMAIN.lo[j] and vals[-1] == LEARNING_DOMAIN.hi[j]
        assert np.allclose(np.diff(vals), 0.5)
    assert len(grid_states(0.2, rng)) == 51 * 51 * 21 * 11     # the good model's data


# ----- uniform error bound ---------------------------------------------------------------

def test_cone_field_is_exact_against_brute_force(rng):
    z = rng.uniform(0, 1, (3000, 4))
    r = rng.uniform(0, 0.5, 3000)       # large spread: the k-NN certificate often fails
    q = rng.uniform(-0.5, 1.5, (400, 4))
    brute = (r[None] + 3.0 * np.linalg.norm(q[:, None] - z[None], axis=2)).min(axis=1)
    np.testing.assert_allclose(cone_field_value(q, z, r, 3.0), brute, rtol=0, atol=1e-12)


def test_ueb_single_point_is_residual_plus_L_times_farthest_corner():
    unit = Box((0, 0, 0, 0), (1, 1, 1, 1))
    sup = sup_cone_field(np.zeros((1, 4)), np.array([0.3]), 5.0, unit, initial_side=0.5,
                         rel_tol=0.0, abs_tol=1e-3)
    exact = 0.3 + 5.0 * 2.0
    assert sup.converged and sup.lower <= exact <= sup.value <= exact + 1e-3
    assert np.linalg.norm(sup.argmax - 1.0) < 1e-3 / 5.0 * 2      # the far corner


def test_ueb_of_grid_data_is_L_times_the_covering_radius():
    """Zero residuals on a grid of spacing h: sup F = L * half-diagonal of a cell = L h."""
    unit = Box((0, 0, 0, 0), (1, 1, 1, 1))
    axes = np.linspace(0, 1, 3)
    z = np.stack([a.ravel() for a in np.meshgrid(*[axes] * 4, indexing="ij")], axis=1)
    sup = sup_cone_field(z, np.zeros(len(z)), 2.0, unit, initial_side=1.0, rel_tol=0.01)
    exact = 2.0 * 0.5
    assert sup.converged and sup.lower <= exact + 1e-12
    assert exact <= sup.value <= exact * 1.01 + 1e-3


def test_ueb_bounds_a_dense_sample_and_the_eeb_adds_exactly(rng):
    z = rng.uniform(0, 1, (500, 4))
    r = rng.uniform(0, 0.2, 500)
    unit = Box((0, 0, 0, 0), (1, 1, 1, 1))
    sup = sup_cone_field(z, r, 8.0, unit, initial_side=0.5, rel_tol=0.0, abs_tol=1e-3)
    sample = cone_field_value(rng.uniform(0, 1, (100_000, 4)), z, r, 8.0)
    assert sup.converged and sample.max() <= sup.value <= sup.lower + 1e-3
    assert cone_field_value(sup.argmax, z, r, 8.0)[0] == pytest.approx(sup.lower, abs=1e-12)
    shifted = sup_cone_field(z, r + 0.1, 8.0, unit, initial_side=0.5, rel_tol=0.0,
                             abs_tol=1e-3)
    assert abs((shifted.value - sup.value) - 0.1) <= 1e-3
    assert abs((shifted.lower - sup.lower) - 0.1) <= 1e-3


def test_ueb_budget_gives_a_larger_but_valid_bound(rng):
    z = rng.uniform(0, 1, (500, 4))
    r = rng.uniform(0, 0.2, 500)
    unit = Box((0, 0, 0, 0), (1, 1, 1, 1))
    full = sup_cone_field(z, r, 8.0, unit, rel_tol=0.0, abs_tol=1e-3, initial_side=0.5)
    capped = sup_cone_field(z, r, 8.0, unit, rel_tol=0.0, abs_tol=1e-3, initial_side=0.5,
                            max_boxes=200, batch=16)
    assert not capped.converged and capped.boxes <= 200
    assert capped.value >= full.value - 1e-12 and capped.lower <= full.value


def test_grid_covering_radius_and_the_grid_bound(rng):
    unit = Box((0, 0, 0, 0), (1, 1, 1, 1))
    axes = [np.linspace(0, 1, 3), np.linspace(0, 1, 5), np.array([0.0, 0.3, 1.0]),
            np.linspace(0, 1, 2)]
    z = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    rho = 0.5 * math.sqrt(0.5 ** 2 + 0.25 ** 2 + 0.7 ** 2 + 1.0 ** 2)
    assert grid_covering_radius(z, unit) == pytest.approx(rho, rel=1e-14)
    # it is the covering radius: the farthest point of the domain from the grid
    far = cone_field_value(rng.uniform(0, 1, (50_000, 4)), z, np.zeros(len(z)), 1.0).max()
    corner = cone_field_value(np.array([[0.25, 0.125, 0.65, 0.5]]), z, np.zeros(len(z)), 1.0)
    assert far <= rho and corner[0] == pytest.approx(rho, rel=1e-12)
    assert grid_covering_radius(z[1:], unit) is None              # a point missing
    assert grid_covering_radius(z * 0.9, unit) is None            # does not span the domain
    assert grid_covering_radius(rng.uniform(0, 1, (300, 4)), unit) is None


def test_ueb_uses_the_grid_bound_for_grid_data():
    x = grid_states(1.0, np.random.default_rng(0))
    d = true_disturbance(x)
    model = ExportedMLP.zero()
    u = uniform_error_bound(model, x, d, lipschitz_d=4.0, lipschitz_dhat=0.0,
                            max_boxes=2_000)
    resid = np.linalg.norm(d, axis=1)
    assert u.grid_bound == pytest.approx(resid.max() + 4.0 * 1.0, rel=1e-12)   # rho = 1
    assert u.value == min(u.grid_bound, u.branch_and_bound_value) and u.value >= u.lower


def test_sup_norm_bound_recovers_b_d_for_the_true_disturbance():
    """sup ||d|| over the domain is 2.5 sqrt(2) = b_d (at p = (5, 5), |v| maximal)."""
    sup = sup_norm_bound(lambda x: true_disturbance(x), 4.0)
    b_d = DisturbanceBounds().bound
    assert sup.lower <= b_d <= sup.value <= sup.lower * 1.02 + 1e-3
    assert sup_norm_bound(ExportedMLP.zero(), 0.0).value == 0.0


def test_uniform_error_bound_of_a_model(trained, small_data):
    x, d = small_data
    bounds = DisturbanceBounds()
    u = uniform_error_bound(trained.model, x, d, lipschitz_d=bounds.lipschitz,
                            label_error_bound=0.1, max_boxes=200_000, bound_d=bounds.bound)
    resid = np.linalg.norm(d - trained.model(x), axis=1)
    assert u.max_residual == pytest.approx(resid.max() + 0.1)
    assert u.lipschitz_dhat == trained.model.lipschitz_bound()
    assert u.value >= u.lower >= resid.min() + 0.1
    # the bound holds at fresh points of the domain (it is a bound on the true error)
    fresh = sample_domain_states(20_000, np.random.default_rng(99))
    err = np.linalg.norm(true_disturbance(fresh) - trained.model(fresh), axis=1)
    assert err.max() <= u.tightest <= u.value
    assert u.trivial_bound == pytest.approx(bounds.bound + u.sup_dhat_norm)
    dhat = np.linalg.norm(trained.model(fresh), axis=1).max()
    assert dhat <= u.sup_dhat_norm
    with pytest.raises(ValueError, match="lipschitz_d"):
        uniform_error_bound(trained.model, x, d, lipschitz_d=-1.0)


def test_true_disturbance_lipschitz_constant_is_below_L_d():
    """The UEB uses L_d = 4 (the paper): the Jacobian norm of the true d over the domain
    (analytic, checked against finite differences) peaks at 3.44."""
    g = [np.linspace(LEARNING_DOMAIN.lo[j], LEARNING_DOMAIN.hi[j], n)
         for j, n in enumerate((81, 81, 21, 11))]
    P = np.stack([a.ravel() for a in np.meshgrid(*g, indexing="ij")], axis=1)
    px, pz, vx, vz = P.T
    q = (px - 5) ** 2 + (pz - 5) ** 2 + 1
    e = 0.5 * (vx ** 2 + vz ** 2)
    grad = np.stack([e * 2 * (px - 5) / q ** 2, e * 2 * (pz - 5) / q ** 2, -vx / q, -vz / q],
                    axis=1)                           # gradient of d_1 = -e / q
    x = np.zeros((5, 6))
    x[:, [0, 1, 3, 4]] = P[[3, 500, 7000, 20000, 40000]]
    for xi, gi in zip(x, grad[[3, 500, 7000, 20000, 40000]], strict=True):
        fd = [(true_disturbance(xi + h)[0] - true_disturbance(xi - h)[0]) / 2e-6
              for h in 1e-6 * np.eye(6)[[0, 1, 3, 4]]]
        np.testing.assert_allclose(fd, gi, atol=1e-7)
    jac_norm = math.sqrt(2) * np.linalg.norm(grad, axis=1)     # d = d_1 [1, 1]
    assert 3.4 < jac_norm.max() <= DisturbanceBounds().lipschitz


# ----- command -------------------------------------------------------------------------

def test_train_command_from_an_estimated_dataset(tmp_path, rng):
    ds = _estimated_dataset(rng, n=900, flights=9)
    data_path = ds.save(tmp_path / "exploration.npz")
    kw = dict(dataset=data_path, network=TINY, training=QUICK, progress=False,
              eval_samples=2000, ueb_options={"max_boxes": 50_000}, verbose=False)
    out = train_command("moderate", out=tmp_path / "moderate.npz", **kw)
    model = load_learned_model("moderate", path=out)
    meta = model.meta
    assert model.lipschitz_bound() <= meta["lipschitz"]["setting"] == 4.0
    assert meta["n_train_samples"] == 900
    assert meta["ueb"]["labels_plus_eeb"]["label_error_bound"] == 0.1
    assert meta["ueb"]["true_labels"]["label_error_bound"] == 0.0
    assert meta["data"]["sha256"] and meta["data"]["label_kind"] == "estimated"
    assert len(meta["metrics"]["held_out"]["rmse"]) == 2
    poor = load_learned_model("poor", path=train_command(
        "poor", out=tmp_path / "poor.npz", **kw))
    assert poor.meta["n_train_samples"] == 100 and "groups [0]" in poor.meta["data"]["selection"]


def test_train_command_errors(tmp_path):
    with pytest.raises(ValueError, match="poor, moderate, good"):
        train_command("none")
    with pytest.raises(DatasetError, match="decm-mj explore"):
        train_command("moderate", dataset=tmp_path / "absent.npz", progress=False)
    with pytest.raises(LipschitzBoundError):
        train_command("good", lipschitz=0.0, progress=False)


def test_rmse_on_states_of_exact_and_zero_models(rng):
    from decm_mj.learning.recipes import rmse_on_states

    x = sample_domain_states(500, rng)
    exact = rmse_on_states(lambda s: true_disturbance(s), x)
    zero = rmse_on_states(ExportedMLP.zero(), x)
    assert exact["rmse"] == [0.0, 0.0]
    assert zero["rmse"] == zero["zero_model_rmse"]
    d = true_disturbance(x)[:, 0]
    assert zero["rmse"][0] == pytest.approx(math.sqrt((d ** 2).mean()), rel=1e-14)


def test_good_recipe_uses_true_labels():
    assert RECIPES["good"].grid_spacing == 0.2
    ds = true_label_dataset(grid_states(2.5, np.random.default_rng(0)))
    assert np.array_equal(ds.labels, true_disturbance(ds.x)) and ds.label_error_bound == 0


# ----- the shipped good model (the learned-model acceptance; a missing file fails) ---------------

def test_cached_good_model_meets_the_acceptance_numbers():
    good = load_learned_model("good")
    held = held_out_rmse(good, n=20_000, seed=4242)         # a sample it has never seen
    assert max(held["rmse"]) <= 0.05
    assert min(held["zero_model_rmse"]) > 0.17
    assert good.lipschitz_bound() <= good.meta["lipschitz"]["setting"]
    ueb = good.meta["ueb"]["labels_plus_eeb"]
    assert ueb["value"] >= ueb["lower"] >= ueb["max_residual"] - 1e-12
    assert held["max_abs_error"] * math.sqrt(2) <= ueb["value"]


def test_cached_good_model_evaluators_agree(rng):
    import casadi as ca

    good = load_learned_model("good")
    x = sample_domain_states(30, rng)
    ref = good(x)
    fn = good.casadi_function()
    sx = ca.SX.sym("x", 6, 1)
    fs = ca.Function("f", [sx], [good.casadi_expression(sx)])
    for xi, r in zip(x, ref, strict=True):
        np.testing.assert_allclose(good.evaluate_one(xi), r, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(fn(xi)).ravel(), r, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(fs(xi)).ravel(), r, rtol=0, atol=1e-9)
    # a plain float64 torch MLP from the stored weights
    h = torch.tensor(select_inputs(x))
    for k, (W, b) in enumerate(zip(good.weights, good.biases, strict=True)):
        h = h @ torch.tensor(W).T + torch.tensor(b)
        if k < len(good.weights) - 1:
            h = torch.tanh(h)
    np.testing.assert_allclose(h.numpy(), ref, rtol=0, atol=1e-9)
