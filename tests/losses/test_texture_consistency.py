import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.losses import (
    TextureConsistencyLoss,
    fit_gain_bias,
    group_pairs,
    texture_consistency_loss,
    texture_consistency_loss_naive,
)


def _case(seed, batch=7, channels=3, res=6, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    texture = torch.rand(batch, channels, res, res, generator=g, dtype=dtype)
    visibility = (torch.rand(batch, 1, res, res, generator=g) > 0.35).to(dtype)
    group = torch.randint(0, 3, (batch,), generator=g)
    weight = torch.rand(batch, 1, res, res, generator=g, dtype=dtype)
    return texture, visibility, group, weight


@pytest.mark.parametrize("pairs", ["all", "consecutive"])
@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
@pytest.mark.parametrize("photometric", [False, True])
@pytest.mark.parametrize("weighted", [False, True])
def test_matches_naive_loop_value_and_gradient(pairs, penalty, photometric, weighted):
    texture, visibility, group, weight = _case(hash((pairs, penalty)) % 100)
    kwargs = dict(
        pairs=pairs,
        penalty=penalty,
        eps=0.05,
        photometric=photometric,
        texel_weight=weight if weighted else None,
    )
    a = texture.clone().requires_grad_()
    b = texture.clone().requires_grad_()
    fast = texture_consistency_loss(a, visibility, group, **kwargs)
    slow = texture_consistency_loss_naive(b, visibility, group, **kwargs)
    torch.testing.assert_close(fast, slow)
    fast.backward()
    slow.backward()
    torch.testing.assert_close(a.grad, b.grad)


def test_reduction_none_gives_each_pair(dtype, device):
    texture, visibility, group, _ = _case(3, dtype=dtype)
    texture, visibility, group = texture.to(device), visibility.to(device), group.to(device)
    per_pair = texture_consistency_loss(texture, visibility, group, reduction="none")
    i, j = group_pairs(group)
    assert per_pair.shape == i.shape
    for k, (a, b) in enumerate(zip(i.tolist(), j.tolist())):
        single = texture_consistency_loss(
            texture[[a, b]], visibility[[a, b]], torch.zeros(2, dtype=torch.long, device=device)
        )
        torch.testing.assert_close(per_pair[k], single)


@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
def test_gradcheck(penalty):
    # (with photometric=True the fit is held constant on purpose, so finite
    # differences of the whole loss are not its gradient; see the test below)
    texture, visibility, group, weight = _case(5, batch=5, channels=2, res=3)
    texture.requires_grad_()
    assert torch.autograd.gradcheck(
        lambda t: texture_consistency_loss(
            t, visibility, group, penalty=penalty, eps=0.1, texel_weight=weight
        ),
        (texture,),
    )


def test_pairs_never_cross_groups():
    texture = torch.zeros(4, 3, 4, 4, dtype=torch.float64)
    texture[2:] = 1.0  # the second person looks different from the first
    visibility = torch.ones(4, 1, 4, 4, dtype=torch.float64)
    group = torch.tensor([0, 0, 1, 1])
    assert float(texture_consistency_loss(texture, visibility, group)) == 0.0
    # the same frames in one group would disagree: the grouping is what keeps it 0
    assert float(texture_consistency_loss(texture, visibility, torch.zeros(4).long())) > 0.5


def test_convention_normalised_by_covisible_texels():
    # a constant disagreement of 0.25 per texel and channel gives 0.25, however much
    # of the texture is co-visible
    texture = torch.zeros(2, 3, 8, 8, dtype=torch.float64)
    texture[1] = 0.25
    group = torch.tensor([5, 5])
    for visible in (1, 7, 64):
        visibility = torch.zeros(2, 1, 8, 8, dtype=torch.float64)
        visibility.view(2, -1)[:, :visible] = 1.0
        torch.testing.assert_close(
            texture_consistency_loss(texture, visibility, group), torch.tensor(0.25).double()
        )
    # texels visible in one frame only do not count
    visibility = torch.ones(2, 1, 8, 8, dtype=torch.float64)
    visibility[0, 0, :4] = 0.0
    texture[1, :, :4] = 100.0
    torch.testing.assert_close(
        texture_consistency_loss(texture, visibility, group), torch.tensor(0.25).double()
    )


def test_bool_visibility_equals_float():
    texture, visibility, group, _ = _case(8)
    torch.testing.assert_close(
        texture_consistency_loss(texture, visibility.bool(), group),
        texture_consistency_loss(texture, visibility, group),
    )


@pytest.mark.parametrize(
    "group, visible",
    [
        (torch.tensor([0, 0, 0]), False),  # zero visibility
        (torch.tensor([0, 1, 2]), True),  # single-frame groups
        (torch.tensor([0, 1, 1]), "disjoint"),  # the only pair sees disjoint texels
    ],
)
@pytest.mark.parametrize("photometric", [False, True])
def test_no_covisible_texel_is_exactly_zero_with_zero_gradient(group, visible, photometric):
    texture = torch.rand(3, 3, 4, 4, dtype=torch.float64, requires_grad=True)
    visibility = torch.zeros(3, 1, 4, 4, dtype=torch.float64)
    if visible is True:
        visibility[:] = 1.0
    elif visible == "disjoint":
        visibility[1, :, :2] = 1.0
        visibility[2, :, 2:] = 1.0
    for penalty in ("l1", "l2", "charbonnier"):
        texture.grad = None
        loss = texture_consistency_loss(
            texture, visibility, group, penalty=penalty, photometric=photometric
        )
        loss.backward()
        assert float(loss.detach()) == 0.0
        assert bool((texture.grad == 0).all())
        per_pair = texture_consistency_loss(
            texture, visibility, group, photometric=photometric, reduction="none"
        )
        assert bool((per_pair == 0).all())


def test_empty_batch_is_zero():
    loss = texture_consistency_loss(
        torch.zeros(0, 3, 4, 4), torch.zeros(0, 1, 4, 4), torch.zeros(0, dtype=torch.long)
    )
    assert float(loss) == 0.0


def test_photometric_removes_an_illumination_change():
    g = torch.Generator().manual_seed(2)
    base = torch.rand(1, 3, 8, 8, generator=g, dtype=torch.float64)
    texture = torch.cat([base, 1.4 * base + 0.1])
    visibility = torch.ones(2, 1, 8, 8, dtype=torch.float64)
    group = torch.tensor([0, 0])
    plain = texture_consistency_loss(texture, visibility, group)
    fitted = texture_consistency_loss(texture, visibility, group, photometric=True)
    assert float(plain) > 0.1
    assert float(fitted) < 1e-3


@pytest.mark.parametrize("path", ["default", "reference"])
def test_photometric_fit_is_not_differentiated(path, monkeypatch):
    """On the native pair sums (CPU) and on their PyTorch reference (every other device)."""
    if path == "reference":
        import kornia_tpose.kernels.pairs as pairs

        monkeypatch.setattr(pairs, "_kernel_applies", lambda *args: False)
    texture, visibility, group, _ = _case(4, batch=2)
    group = torch.tensor([0, 0])
    t = texture.clone().requires_grad_()
    loss = texture_consistency_loss(t, visibility, group, penalty="l2", photometric=True)
    loss.backward()
    mask = visibility[0] * visibility[1]
    gain, bias = fit_gain_bias(texture[:1], texture[1:], mask[None])
    t2 = texture.clone().requires_grad_()
    residual = gain[0, :, None, None] * t2[0] + bias[0, :, None, None] - t2[1]
    manual = (mask * residual**2).sum() / (3 * mask.sum())
    manual.backward()
    torch.testing.assert_close(loss, manual)
    torch.testing.assert_close(t.grad, t2.grad)


@pytest.mark.parametrize("path", ["default", "reference"])
def test_visibility_and_weights_are_detached(path, monkeypatch):
    """On the native pair sums (CPU) and on their PyTorch reference (every other device)."""
    if path == "reference":
        import kornia_tpose.kernels.pairs as pairs

        monkeypatch.setattr(pairs, "_kernel_applies", lambda *args: False)
    texture, visibility, group, weight = _case(6)
    texture.requires_grad_()
    visibility.requires_grad_()
    weight.requires_grad_()
    texture_consistency_loss(texture, visibility, group, texel_weight=weight).backward()
    assert visibility.grad is None and weight.grad is None


def test_module_forwards_options(dtype, device):
    texture, visibility, group, weight = _case(9, dtype=dtype)
    texture, visibility, weight = texture.to(device), visibility.to(device), weight.to(device)
    group = group.to(device)
    module = TextureConsistencyLoss(pairs="consecutive", penalty="charbonnier", eps=0.2)
    torch.testing.assert_close(
        module(texture, visibility, group, texel_weight=weight),
        texture_consistency_loss(
            texture, visibility, group, pairs="consecutive", penalty="charbonnier", eps=0.2,
            texel_weight=weight,
        ),
    )


def test_bad_input_names_the_argument():
    texture = torch.rand(4, 3, 8, 8)
    visibility = torch.ones(4, 1, 8, 8)
    group = torch.tensor([0, 0, 1, 1])
    with pytest.raises(ShapeError, match="visibility"):
        texture_consistency_loss(texture, torch.ones(4, 1, 8, 7), group)
    with pytest.raises(ShapeError, match="visibility"):
        texture_consistency_loss(texture, torch.ones(3, 1, 8, 8), group)
    with pytest.raises(ShapeError, match="group"):
        texture_consistency_loss(texture, visibility, torch.tensor([0, 0, 1]))
    with pytest.raises(TypeError, match="group"):
        texture_consistency_loss(texture, visibility, torch.zeros(4))
    with pytest.raises(TypeError, match="visibility"):
        texture_consistency_loss(texture, visibility.long(), group)
    with pytest.raises(ShapeError, match="texel_weight"):
        texture_consistency_loss(texture, visibility, group, texel_weight=torch.ones(4, 3, 8, 8))
    with pytest.raises(ValueError, match="penalty"):
        texture_consistency_loss(texture, visibility, group, penalty="huber")
    with pytest.raises(ValueError, match="reduction"):
        texture_consistency_loss(texture, visibility, group, reduction="sum")


def _loop_l1(texture, visibility, group, texel_weight=None):
    """Texel by texel: sum m |A_i - A_j| / (C sum m) over the pairs i < j of a group."""
    num = den = 0.0
    batch, channels, height, width = texture.shape
    for i in range(batch):
        for j in range(i + 1, batch):
            if int(group[i]) != int(group[j]):
                continue
            for y in range(height):
                for x in range(width):
                    m = float(visibility[i, 0, y, x]) * float(visibility[j, 0, y, x])
                    if texel_weight is not None:
                        m *= float(texel_weight[i, 0, y, x]) * float(texel_weight[j, 0, y, x])
                    for c in range(channels):
                        num += m * abs(float(texture[i, c, y, x]) - float(texture[j, c, y, x]))
                    den += m * channels
    return num / den


@pytest.mark.parametrize("fn", [texture_consistency_loss, texture_consistency_loss_naive])
def test_zero_texel_weight_removes_exactly_that_region(fn):
    texture, visibility, group, weight = _case(11, batch=5, res=5)
    weight[:, :, :2] = 0.0  # the top two texel rows of every image count for nothing
    got = fn(texture, visibility, group, texel_weight=weight)
    assert abs(float(got) - _loop_l1(texture, visibility, group, weight)) < 1e-12
    # ... which is the loss with those texels not visible (and weights 1 elsewhere)
    ones = torch.ones_like(weight)
    ones[:, :, :2] = 0.0
    unweighted = fn(texture, visibility * ones, group)
    assert abs(float(unweighted) - _loop_l1(texture, visibility * ones, group)) < 1e-12
    # and the weights matter: without them the value differs
    assert abs(float(fn(texture, visibility, group)) - float(got)) > 1e-3


def test_a_bad_penalty_or_width_is_refused_by_name():
    texture, visibility, group = torch.rand(2, 3, 4, 4), torch.ones(2, 1, 4, 4), torch.zeros(2)
    group = group.long()
    with pytest.raises(ValueError, match="penalty"):
        texture_consistency_loss(texture, visibility, group, penalty="l3")
    with pytest.raises(ValueError, match="eps"):
        texture_consistency_loss(texture, visibility, group, penalty="charbonnier", eps=0.0)
    assert torch.isfinite(texture_consistency_loss(texture, visibility, group, penalty="l1",
                                                   eps=0.0))  # l1 has no width


def test_the_loss_hands_its_options_to_the_pair_sums_and_the_kernel_runs(monkeypatch):
    """The wire from the loss to kernels.pairs: penalty, width, the photometric gain and
    bias, and (on the CPU, kernel built) the native path taken."""
    import kornia_tpose.kernels.pairs as pairs
    import kornia_tpose.losses.texture_consistency as module

    calls, ran = [], []
    original = module.pair_residual_sums

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, "pair_residual_sums", spy)
    monkeypatch.setattr(pairs._PairSums, "apply",
                        lambda *a, _apply=pairs._PairSums.apply: ran.append(1) or _apply(*a))
    gen = torch.Generator().manual_seed(0)
    texture = torch.rand(4, 3, 8, 8, generator=gen)
    visibility = (torch.rand(4, 1, 8, 8, generator=gen) > 0.3).float()
    group = torch.tensor([0, 0, 1, 1])
    fast = texture_consistency_loss(texture, visibility, group, penalty="charbonnier",
                                    eps=0.2, photometric=True)
    (options,) = calls
    assert options["penalty"] == "charbonnier" and options["eps"] == 0.2
    assert options["gain"].shape == options["bias"].shape == (2, 3)
    assert bool(ran) == pairs.native_pairs_available()
    slow = texture_consistency_loss_naive(texture, visibility, group, penalty="charbonnier",
                                          eps=0.2, photometric=True)
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-6)
    texture_consistency_loss(texture, visibility, group)
    assert calls[-1]["gain"] is None and calls[-1]["penalty"] == "l1"
