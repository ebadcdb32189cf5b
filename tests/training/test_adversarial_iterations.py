"""TexturePoseModule's adversarial prior: which estimates it scores, and the shape score.

``adversarial_iterations="all"`` is HMR's (``src/trainer.py``): every refinement
iteration's rotations and shapes go to the discriminator, against as many real
samples, and the generator's term is the mean over them all. A pool of real poses
without shapes leaves the discriminator's shape score out of both losses.

The expected values come from the regressor's raw iteration vectors, decoded here by
a Gram-Schmidt loop written from the 6D convention, and from LSGAN sums written out.
"""

from dataclasses import replace

import pytest
import torch

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.models import PoseRegressor, PoseShapeDiscriminator, SmallConvBackbone  # noqa: E402
from kornia_tpose.models.outputs import RegressorOutputError  # noqa: E402
from kornia_tpose.models.regressor import RegressorOutput  # noqa: E402
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule  # noqa: E402
from kornia_tpose.training.prior.real_poses import RealPoseSampler  # noqa: E402
from kornia_tpose.training.synthetic.motion import random_poses  # noqa: E402

ITERATIONS = 3


class _Recording(torch.nn.Module):
    """A discriminator that records every input it scores (detached copies)."""

    def __init__(self, disc):
        super().__init__()
        self.disc = disc
        self.calls = []

    def forward(self, rotmats, betas):
        self.calls.append((rotmats.detach().clone(), betas.detach().clone()))
        return self.disc(rotmats, betas)


class _Keeping(torch.nn.Module):
    """A regressor that keeps its last output (to decode its iterations by hand)."""

    def __init__(self, regressor):
        super().__init__()
        self.regressor = regressor
        self.last = None

    def forward(self, *inputs):
        self.last = self.regressor(*inputs)
        return self.last


def _weights(**on):
    return LossWeights(**{name: 0.0 for name in LossWeights().as_dict()} | on)


def _pool(shapes=True, size=32):
    g = torch.Generator().manual_seed(0)
    return RealPoseSampler(random_poses(size, g),
                           0.5 * torch.randn(size, 10, generator=g) if shapes else None)


def _module(body, iterations="all", shapes=True, weights=None, seed=0):
    torch.manual_seed(seed)
    regressor = _Keeping(PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=16),
                                       hidden=32, dropout=0.0, iterations=ITERATIONS))
    disc = _Recording(PoseShapeDiscriminator(pose_hidden=16))
    config = TexturePoseConfig(weights=weights or _weights(keypoints=1.0, adversarial=1.0),
                               adversarial_iterations=iterations)
    return TexturePoseModule(regressor, body, discriminator=disc, real_poses=_pool(shapes),
                             config=config)


def _batch(data, count=4):
    return collate_samples(data.samples(torch.arange(count), labels="keypoints"))


def _gram_schmidt(rot6d):
    """``(..., 6)`` interleaved ``(R00, R01, R10, R11, R20, R21)`` to ``(..., 3, 3)``, looped."""
    flat = rot6d.reshape(-1, 6)
    out = torch.empty(flat.shape[0], 3, 3, dtype=rot6d.dtype)
    for n, x in enumerate(flat):
        a1 = torch.stack([x[0], x[2], x[4]])
        a2 = torch.stack([x[1], x[3], x[5]])
        b1 = a1 / a1.norm()
        b2 = a2 - b1.dot(a2) * b1
        b2 = b2 / b2.norm()
        b3 = torch.stack([b1[1] * b2[2] - b1[2] * b2[1], b1[2] * b2[0] - b1[0] * b2[2],
                          b1[0] * b2[1] - b1[1] * b2[0]])
        out[n] = torch.stack([b1, b2, b3], dim=1)  # the columns
    return out.reshape(*rot6d.shape[:-1], 3, 3)


def _by_hand(iterations, num_joints=24, num_betas=10):
    """Each iteration's non-root rotations and betas, stacked iteration after iteration."""
    rotmats, betas = [], []
    for params in iterations:
        params = params.detach()
        rot6d = params[:, : 6 * num_joints].reshape(params.shape[0], num_joints, 6)
        rotmats.append(_gram_schmidt(rot6d)[:, 1:])
        betas.append(params[:, 6 * num_joints : 6 * num_joints + num_betas])
    return torch.cat(rotmats), torch.cat(betas)


def _lsgan_generator(scores, columns):
    """``sum_k mean_b (D_k - 1)^2`` over the first ``columns`` columns, written out."""
    rows = scores.shape[0]
    return sum(sum((float(scores[b, k]) - 1.0) ** 2 for b in range(rows)) / rows
               for k in range(columns))


def test_config_refuses_an_unknown_choice():
    with pytest.raises(ValueError, match="adversarial_iterations"):
        TexturePoseConfig(adversarial_iterations="every")
    assert TexturePoseConfig().adversarial_iterations == "final"


@pytest.mark.parametrize("iterations", ["all", "final"])
def test_the_generator_term_scores_every_iteration(tiny_benchmark, synthetic_body_and_layout,
                                                   iterations):
    body, _ = synthetic_body_and_layout
    module = _module(body, iterations, weights=_weights(adversarial=1.0))
    batch = _batch(tiny_benchmark)
    term = float(module.loss(batch)[0].terms["adversarial"].detach())
    out = module.regressor.last
    assert len(out.iterations) == ITERATIONS
    scored = out.iterations if iterations == "all" else out.iterations[-1:]
    rotmats, betas = _by_hand(scored)
    (fed_rotmats, fed_betas), = module.discriminator.calls
    # exactly the decoded iteration vectors, iteration t in rows t * B .. (t + 1) * B - 1
    assert fed_rotmats.shape == (len(scored) * len(batch), 23, 3, 3)
    torch.testing.assert_close(fed_rotmats, rotmats, atol=1e-6, rtol=0)
    torch.testing.assert_close(fed_betas, betas, atol=0, rtol=0)
    with torch.no_grad():
        scores = module.discriminator.disc(rotmats, betas)
    # HMR's encoder term: the mean over all T * B estimates (the final one's alone with
    # "final"), summed over the 25 scores
    assert term == pytest.approx(_lsgan_generator(scores, 25), rel=1e-5)
    if iterations == "all":
        with torch.no_grad():
            last = module.discriminator.disc(*_by_hand(out.iterations[-1:]))
        assert abs(term - _lsgan_generator(last, 25)) > 1e-4  # the iterations tell


class _Loader(pl.LightningDataModule):
    def __init__(self, data, count):
        super().__init__()
        self.dataset = SampleListDataset(data.samples(torch.arange(count), labels="keypoints"))
        self.count = count

    def train_dataloader(self):
        return torch.utils.data.DataLoader(self.dataset, batch_sampler=[list(range(self.count))],
                                           collate_fn=collate_samples)


def _fit_one_batch(module, data, root, count=4):
    trainer = pl.Trainer(max_steps=module.trainer_steps(1), default_root_dir=root,
                         accelerator="cpu", logger=False, enable_progress_bar=False,
                         enable_model_summary=False, enable_checkpointing=False,
                         limit_val_batches=0, num_sanity_val_steps=0)
    trainer.fit(module, datamodule=_Loader(data, count))


@pytest.mark.parametrize("iterations", ["all", "final"])
def test_the_discriminator_step_takes_every_iteration_and_as_many_reals(
        tiny_benchmark, synthetic_body_and_layout, tmp_path, iterations):
    body, _ = synthetic_body_and_layout
    module = _module(body, iterations)
    # the regressor's output of the step (its weights change before the discriminator's)
    _fit_one_batch(module, tiny_benchmark, tmp_path, count=4)
    out = module.regressor.last
    scored = out.iterations if iterations == "all" else out.iterations[-1:]
    rotmats, betas = _by_hand(scored)
    fakes = len(scored) * 4
    calls = module.discriminator.calls
    # the generator's term, then the discriminator step: real samples, then the fakes
    assert len(calls) == 3
    generator_call, real_call, fake_call = calls
    for fed_rotmats, fed_betas in (generator_call, fake_call):
        torch.testing.assert_close(fed_rotmats, rotmats, atol=1e-6, rtol=0)
        torch.testing.assert_close(fed_betas, betas, atol=0, rtol=0)
    # HMR's balance: as many real samples as fakes (batch * num_stage)
    assert real_call[0].shape == (fakes, 23, 3, 3) and real_call[1].shape == (fakes, 10)
    pool = module.real_poses
    drawn = pool.sample(fakes, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(real_call[0], drawn.rotmats)
    torch.testing.assert_close(real_call[1], drawn.betas)


class _NoIterations(torch.nn.Module):
    """A regressor of a user's own: the final parameters only."""

    def __init__(self, regressor, iterations):
        super().__init__()
        self.regressor, self.iterations = regressor, iterations

    def forward(self, images):
        out = self.regressor(images)
        if self.iterations == "absent":
            return {"rot6d": out.rot6d, "betas": out.betas, "camera": out.camera}
        if self.iterations == "empty":
            return replace(out, iterations=[])
        if self.iterations == "narrow":  # vectors of another layout (a 3D pose)
            return replace(out, iterations=[x[:, 24 * 3:] for x in out.iterations])
        # "stale": not the final estimate's (e.g. kept before a post-processing)
        return RegressorOutput(out.rot6d, out.rotmats, out.betas + 1.0, out.camera,
                               out.iterations)


@pytest.mark.parametrize("kind, message", [
    ("absent", "keeps no iterations"), ("empty", "keeps no iterations"),
    ("narrow", r"iterations\[0\] must be a flat parameter vector"),
    ("stale", "last iteration is not its final estimate"),
])
def test_all_needs_an_output_with_iterations(tiny_benchmark, synthetic_body_and_layout,
                                             kind, message):
    body, _ = synthetic_body_and_layout
    module = _module(body, "all")
    module.regressor = _NoIterations(module.regressor, kind)
    batch = _batch(tiny_benchmark)
    with pytest.raises(RegressorOutputError, match=message) as error:
        module.loss(batch)
    assert "adversarial_iterations" in str(error.value)
    module.config.adversarial_iterations = "final"  # the final estimate alone: fine
    assert "adversarial" in module.loss(batch)[0].terms


def test_a_pool_without_shapes_leaves_the_shape_score_out(tiny_benchmark,
                                                          synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    batch = _batch(tiny_benchmark)
    terms = {}
    for shapes in (True, False):
        if shapes:
            module = _module(body, "all", shapes=True, weights=_weights(adversarial=1.0))
        else:
            with pytest.warns(UserWarning, match="pool has no shapes"):
                module = _module(body, "all", shapes=False, weights=_weights(adversarial=1.0))
        result, _ = module.loss(batch)
        out = module.regressor.last
        term = result.terms["adversarial"]
        grad, = torch.autograd.grad(term, out.iterations[-1])
        terms[shapes] = (float(term), grad)
        with torch.no_grad():
            scores = module.discriminator.disc(*_by_hand(out.iterations))
        # the 23 joint scores and the full pose's always; the shape's only with real shapes
        assert float(term) == pytest.approx(_lsgan_generator(scores, 25 if shapes else 24),
                                            rel=1e-5)
    # no adversarial gradient reaches the betas without real shapes; the pose's is the same
    betas = slice(24 * 6, 24 * 6 + 10)
    assert bool((terms[False][1][:, betas] == 0).all())
    assert float(terms[True][1][:, betas].abs().max()) > 0
    torch.testing.assert_close(terms[False][1][:, : 24 * 6], terms[True][1][:, : 24 * 6])


def test_all_reads_a_regressor_whose_camera_is_spins(tiny_benchmark, synthetic_body_and_layout):
    # the iterations keep the regressor's own camera vectors; read with SPIN's camera
    # convention they differ from the final camera in the paper's: still every iteration
    from kornia_tpose.models.outputs import OutputLayout

    body, _ = synthetic_body_and_layout
    module = _module(body, "all")
    module.config.output = OutputLayout(camera_convention="spin")
    module.loss(_batch(tiny_benchmark))
    fakes = module.discriminator.calls[-1][0]
    expected, _ = _by_hand(module.regressor.last.iterations)
    torch.testing.assert_close(fakes, expected)


class _OwnLayoutIEF(torch.nn.Module):
    """An IEF regressor of its own layout: ``{"pose", "shape", "cam", "iterations"}``.

    Its ``T`` iteration vectors ``[rot6d (6J), betas (K), camera (3)]`` hold random
    rotations in the 6D ``layout``; the final pose is the last one's.
    """

    def __init__(self, layout, batch=4, seed=3):
        super().__init__()
        from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d

        g = torch.Generator().manual_seed(seed)
        self.truth = axis_angle_to_rotmat(torch.randn(ITERATIONS, batch, 24, 3, generator=g))
        rot6d = rotmat_to_rot6d(self.truth, layout).reshape(ITERATIONS, batch, 24 * 6)
        betas = 0.3 * torch.randn(ITERATIONS, batch, 10, generator=g)
        camera = torch.tensor([0.9, 0.0, 0.0]).expand(ITERATIONS, batch, 3)
        self.vectors = torch.nn.Parameter(torch.cat([rot6d, betas, camera], -1))

    def forward(self, images):
        its = list(self.vectors.unbind(0))
        last = its[-1]
        return {"pose": last[:, :144], "shape": last[:, 144:154], "cam": last[:, 154:],
                "iterations": its}


@pytest.mark.parametrize("layout", ["interleaved", "columns"])
def test_all_decodes_the_iterations_in_the_outputs_6d_layout(
        tiny_benchmark, synthetic_body_and_layout, layout):
    # every iteration must be decoded as the final estimate is: as the body decodes
    # the pose of an output whose final vector were that iteration's
    from kornia_tpose.geometry.rotations import rot6d_to_rotmat
    from kornia_tpose.models.outputs import OutputLayout, read_regressor_output

    body, _ = synthetic_body_and_layout
    output = OutputLayout(pose="pose", rot6d_layout=layout, betas="shape", camera="cam")
    regressor = _OwnLayoutIEF(layout)
    disc = _Recording(PoseShapeDiscriminator(pose_hidden=16))
    module = TexturePoseModule(
        regressor, body, discriminator=disc, real_poses=_pool(),
        config=TexturePoseConfig(weights=_weights(adversarial=1.0),
                                 adversarial_iterations="all", output=output))
    module.loss(_batch(tiny_benchmark))
    (fed, _), = disc.calls
    count = len(regressor.truth[0])
    for t, vector in enumerate(regressor.vectors.detach()):
        final = read_regressor_output({"pose": vector[:, :144], "shape": vector[:, 144:154],
                                       "cam": vector[:, 154:]}, output)
        decoded = body(**final.body_kwargs()).rotmats[:, 1:]
        by_hand = rot6d_to_rotmat(vector[:, :144].reshape(count, 24, 6), layout=layout)
        rows = fed[t * count:(t + 1) * count]
        torch.testing.assert_close(rows, decoded, atol=1e-5, rtol=0)
        torch.testing.assert_close(rows, by_hand[:, 1:], atol=1e-5, rtol=0)
        torch.testing.assert_close(rows, regressor.truth[t][:, 1:], atol=1e-5, rtol=0)
