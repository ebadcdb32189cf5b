"""Which way the shared discriminator update pushes the real and the fake scores."""

import copy
import math

import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.training.prior.adversarial import (
    discriminator_scores,
    discriminator_step,
    generator_term,
    iteration_samples,
)
from kornia_tpose.training.prior.real_poses import RealPoseSampler


def _setup(seed=0):
    torch.manual_seed(seed)
    disc = PoseShapeDiscriminator(23, 10, pose_hidden=32)
    g = torch.Generator().manual_seed(seed)
    real = RealPoseSampler(0.2 * torch.randn(256, 24, 3, generator=g),
                           0.5 * torch.randn(256, 10, generator=g))
    # fakes far from the real pool: large rotations, large shapes
    fake_rotmats = axis_angle_to_rotmat(1.5 * torch.randn(16, 23, 3, generator=g))
    fake_betas = 3.0 * torch.randn(16, 10, generator=g)
    return disc, real, fake_rotmats, fake_betas


def _mean_scores(disc, real, fake_rotmats, fake_betas):
    with torch.no_grad():
        sample = real.sample(256, generator=torch.Generator().manual_seed(99))
        return (float(disc(sample.rotmats, sample.betas).mean()),
                float(disc(fake_rotmats, fake_betas).mean()))


def test_discriminator_step_raises_real_and_lowers_fake_scores():
    disc, real, fake_rotmats, fake_betas = _setup()
    optimiser = torch.optim.Adam(disc.parameters(), lr=3e-3)
    real_before, fake_before = _mean_scores(disc, real, fake_rotmats, fake_betas)
    g = torch.Generator().manual_seed(1)
    for _ in range(60):
        discriminator_step(disc, optimiser, real, fake_rotmats, fake_betas, g, 64)
    real_after, fake_after = _mean_scores(disc, real, fake_rotmats, fake_betas)
    # LSGAN targets: real -> 1, fake -> 0 (the fakes start near 0 already)
    assert real_after > real_before + 0.3
    assert real_after > 0.5 > fake_after
    assert (real_after - fake_after) > (real_before - fake_before) + 0.3


def test_generator_term_pulls_fakes_towards_real_scores():
    disc, real, fake_rotmats, fake_betas = _setup(1)
    optimiser = torch.optim.Adam(disc.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(2)
    for _ in range(30):
        discriminator_step(disc, optimiser, real, fake_rotmats, fake_betas, g, 64)
    betas = fake_betas.clone().requires_grad_()
    before = generator_term(disc, fake_rotmats, betas)
    before.backward()
    with torch.no_grad():
        stepped = betas - 0.5 * betas.grad / betas.grad.norm()
        after = generator_term(disc, fake_rotmats, stepped)
        score_before = disc(fake_rotmats, fake_betas)[:, -1].mean()
        score_after = disc(fake_rotmats, stepped)[:, -1].mean()
    # a step down the generator term raises the shape discriminator's score of the fakes
    assert float(after) < float(before)
    assert float(score_after) > float(score_before)


def _hand_lsgan(real_scores, fake_scores, columns):
    """``sum_k [mean_b (D_k(real) - 1)^2 + mean_b D_k(fake)^2]`` over ``columns``, written out."""
    total = 0.0
    for k in range(columns):
        total += sum((float(s) - 1.0) ** 2 for s in real_scores[:, k]) / real_scores.shape[0]
        total += sum(float(s) ** 2 for s in fake_scores[:, k]) / fake_scores.shape[0]
    return total


def test_discriminator_step_without_shapes_leaves_the_shape_score_out():
    disc, real, fake_rotmats, fake_betas = _setup(2)
    shapeless = RealPoseSampler(real.pose, pose_type=real.pose_type, num_joints=23,
                                has_root=False)
    assert not shapeless.has_betas
    # the same poses with zero betas, the mean shape, as real shapes: all 25 scores
    zero_shapes = RealPoseSampler(real.pose, torch.zeros(len(real), 10),
                                  pose_type=real.pose_type, num_joints=23, has_root=False)
    twin = copy.deepcopy(disc)
    losses, grads = {}, {}
    for shape, model, pool in ((False, disc, shapeless), (True, twin, zero_shapes)):
        optimiser = torch.optim.SGD(model.parameters(), lr=0.0)  # keeps the gradients
        losses[shape] = discriminator_step(model, optimiser, pool, fake_rotmats,
                                           fake_betas, torch.Generator().manual_seed(5), 32)
        grads[shape] = {n: p.grad.clone() for n, p in model.named_parameters()}
    sample = shapeless.sample(32, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        real_scores = disc(sample.rotmats, torch.zeros(32, 10))
        fake_scores = disc(fake_rotmats, fake_betas)
    # the 23 joint scores and the full pose's; the shape's, which has no real sample, not
    assert losses[False] == pytest.approx(_hand_lsgan(real_scores, fake_scores, 24), rel=1e-5)
    assert losses[True] == pytest.approx(_hand_lsgan(real_scores, fake_scores, 25), rel=1e-5)
    for name, grad in grads[False].items():
        if name.startswith("shape_head."):
            assert bool((grad == 0).all()), name  # nothing trains the shape score
            assert float(grads[True][name].abs().max()) > 0, name
        else:  # the pose scores learn as they do with the shape's
            torch.testing.assert_close(grad, grads[True][name], rtol=1e-5, atol=1e-7)
    # and an optimiser that steps leaves the shape score as it was
    before = copy.deepcopy(disc.shape_head.state_dict())
    optimiser = torch.optim.Adam(disc.parameters(), lr=1e-2)
    pose_before = disc.pose_head[0].weight.clone()
    for _ in range(3):
        discriminator_step(disc, optimiser, shapeless, fake_rotmats, fake_betas, None, 32,
                           shape=False)
    # asking for the shape score without real shapes is refused, not trained on zeros
    with pytest.raises(ValueError, match="shape: True .* has none"):
        discriminator_step(disc, optimiser, shapeless, fake_rotmats, fake_betas, None, 32,
                           shape=True)
    for name, value in disc.shape_head.state_dict().items():
        assert torch.equal(value, before[name]), name
    assert not torch.equal(disc.pose_head[0].weight, pose_before)


def test_generator_term_without_the_shape_score():
    disc, _, fake_rotmats, fake_betas = _setup(3)
    betas = fake_betas.clone().requires_grad_()
    rotmats = fake_rotmats.clone().requires_grad_()
    term = generator_term(disc, rotmats, betas, shape=False)
    full = generator_term(disc, rotmats, betas)
    with torch.no_grad():
        scores = disc(fake_rotmats, fake_betas)
    expected = [sum((float(s) - 1.0) ** 2 for s in scores[:, k]) / scores.shape[0]
                for k in range(25)]
    assert float(term) == pytest.approx(sum(expected[:24]), rel=1e-5)
    assert float(full) == pytest.approx(sum(expected), rel=1e-5)
    grad_betas, grad_rotmats = torch.autograd.grad(term, (betas, rotmats))
    assert bool((grad_betas == 0).all())  # no pull on the betas from an untrained score
    full_betas, full_rotmats = torch.autograd.grad(full, (betas, rotmats))
    assert float(full_betas.abs().max()) > 0
    torch.testing.assert_close(grad_rotmats, full_rotmats)


def test_discriminator_scores_needs_a_shape_column_to_drop():
    with pytest.raises(ShapeError, match="shape=False"):
        discriminator_scores(lambda r, b: torch.zeros(r.shape[0]), torch.zeros(2, 23, 3, 3),
                             torch.zeros(2, 10), shape=False)


def test_iteration_samples_stacks_each_iteration_decoded():
    g = torch.Generator().manual_seed(4)
    truth = [axis_angle_to_rotmat(torch.randn(3, 24, 3, generator=g)) for _ in range(2)]
    rot6d = [rotmat_to_rot6d(r) for r in truth]
    betas = [torch.randn(3, 10, generator=g) for _ in range(2)]
    vectors = [torch.cat([r.reshape(3, -1), b, torch.randn(3, 3, generator=g)], 1)
               for r, b in zip(rot6d, betas)]
    rotmats, stacked = iteration_samples(vectors, 24, 10)
    assert rotmats.shape == (6, 23, 3, 3) and stacked.shape == (6, 10)
    for t in range(2):  # iteration t in rows 3t .. 3t + 2, the root dropped
        torch.testing.assert_close(rotmats[3 * t: 3 * t + 3], truth[t][:, 1:])
        torch.testing.assert_close(stacked[3 * t: 3 * t + 3], betas[t], rtol=0, atol=0)
    with pytest.raises(ValueError, match="iterations"):
        iteration_samples([], 24, 10)
    with pytest.raises(ShapeError, match=r"iterations\[1\]"):
        iteration_samples([vectors[0], vectors[1][:2]], 24, 10)
    with pytest.raises(ShapeError, match="params"):
        iteration_samples([vectors[0][:, 1:]], 24, 10)


def test_a_pool_of_another_models_betas_is_named():
    # SMPL's 10 betas in the pool, an Anny-sized discriminator of 6: the discriminator
    # said "betas: expected shape (B=2, 6), got (2, 10)" of the user's right betas
    disc = PoseShapeDiscriminator(23, 6, pose_hidden=8)
    optimiser = torch.optim.SGD(disc.parameters(), lr=0.1)
    pool = RealPoseSampler(torch.zeros(20, 72), torch.zeros(20, 10))
    eye = torch.eye(3).expand(2, 23, 3, 3)
    before = copy.deepcopy(disc.state_dict())
    for shape in (None, False):
        with pytest.raises(ShapeError, match=r"^real: expected a pool of real shapes of 6 "
                           r"coefficients \(the discriminator's, PoseShapeDiscriminator."
                           r"num_betas\), got 10 \(RealPoseSampler.betas of shape "
                           r"\(20, 10\)\)"):
            discriminator_step(disc, optimiser, pool, eye, torch.zeros(2, 6), shape=shape)
    for key, value in disc.state_dict().items():  # refused before any step
        assert torch.equal(value, before[key])
    fitting = RealPoseSampler(torch.zeros(20, 72), torch.zeros(20, 6))
    assert math.isfinite(discriminator_step(disc, optimiser, fitting, eye, torch.zeros(2, 6)))


def test_a_pool_of_another_joint_count_is_named():
    disc = PoseShapeDiscriminator(22, 10, pose_hidden=8)
    optimiser = torch.optim.SGD(disc.parameters(), lr=0.1)
    pool = RealPoseSampler(torch.zeros(20, 72), torch.zeros(20, 10))
    with pytest.raises(ShapeError, match=r"^real: expected a pool of real poses of 22 "
                       r"rotations each \(the discriminator's, PoseShapeDiscriminator."
                       r"num_joints\), got 23 per drawn pose"):
        discriminator_step(disc, optimiser, pool, torch.eye(3).expand(2, 22, 3, 3),
                           torch.zeros(2, 10))


def test_a_discriminator_without_sizes_is_compared_with_the_fakes():
    class _Plain(torch.nn.Module):  # a user's discriminator: no num_joints / num_betas
        def __init__(self):
            super().__init__()
            self.inner = PoseShapeDiscriminator(23, 6, pose_hidden=8)

        def forward(self, rotmats, betas):
            return self.inner(rotmats, betas)

    disc = _Plain()
    pool = RealPoseSampler(torch.zeros(20, 72), torch.zeros(20, 10))
    with pytest.raises(ShapeError, match=r"of 6 coefficients \(the discriminator's, "
                       r"fake_betas \(2, 6\)\), got 10"):
        discriminator_step(disc, torch.optim.SGD(disc.parameters(), lr=0.1), pool,
                           torch.eye(3).expand(2, 23, 3, 3), torch.zeros(2, 6))
