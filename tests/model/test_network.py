"""The network: shapes, rigid outputs, each part and each option, built from its config."""

import pytest
import torch

from hapose.geometry import make_se3, rotation_about_axis
from hapose.model import HAPoseNet, ModelConfig
from hapose.model.attention import top_s_select
from hapose.model.cross_scan import cross_edges, reference_scans
from hapose.model.encoder import EdgeConv, PointNorm, edge_features, knn

TINY = {"window": 6, "sampling": {"num_points": 64},
        "encoder": {"k": 8, "normal_lift": (8, 16), "channels": (16, 32), "embed_dim": 32},
        "attention": {"point_layers": 1, "point_ff": 64, "scan_layers": 1, "scan_ff": 64},
        "decoder": {"hidden": (32, 16)}}


def config(**sections) -> ModelConfig:
    """TINY with some sections' keys changed: ``config(attention={"top_s": 4})``."""
    merged = {k: dict(v) if isinstance(v, dict) else v for k, v in TINY.items()}
    for name, values in sections.items():
        if isinstance(values, dict):
            merged[name] = {**merged.get(name, {}), **values}
        else:
            merged[name] = values
    return ModelConfig.model_validate(merged)


def net(**sections):
    torch.manual_seed(0)
    return HAPoseNet(config(**sections)).eval()


def ext(**extensions):
    """A tiny network with these extensions."""
    return net(extensions=extensions)


def scans(B=2, W=6, M=64, C=7, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, W, M, C, generator=g) * 5
    x[..., 3:6] = torch.nn.functional.normalize(x[..., 3:6], dim=-1)
    return x


def test_shapes_identity_first_and_rigid_outputs():
    out = net()(scans())
    assert out.shape == (2, 6, 4, 4)
    assert torch.equal(out[:, 0], torch.eye(4).expand(2, 4, 4))
    R = out[:, 1:, :3, :3]
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(2, 5), atol=1e-5, rtol=0)
    torch.testing.assert_close(out[..., 3, :], torch.tensor([0.0, 0, 0, 1]).expand(2, 6, 4))


def test_untrained_network_predicts_almost_no_motion():
    out = net()(scans())
    torch.testing.assert_close(out, torch.eye(4).expand_as(out), atol=0.05, rtol=0)


def test_fewer_scans_than_the_training_window_and_too_many():
    n = net()
    x = scans(W=6)
    assert n(x[:, :4]).shape == (2, 4, 4, 4)
    assert torch.equal(n(x[:, :1]), torch.eye(4).expand(2, 1, 4, 4))
    with pytest.raises(ValueError, match="window of 7 scans exceeds the training window 6"):
        n(torch.cat([x, x[:, :1]], dim=1))


def test_point_order_does_not_matter():
    n = net()
    x = scans()
    perm = torch.randperm(64, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(n(x[:, :, perm]), n(x), atol=1e-5, rtol=1e-4)


def test_each_option_changes_the_output_where_it_should():
    x = scans()
    base = net()
    out = base(x)
    # Outputs of an untrained network sit near the identity; its scan vectors show the change.
    h = lambda n, points: n.scan_features(points)[0]  # noqa: E731
    close = lambda a, b: torch.allclose(a, b, atol=1e-4)  # noqa: E731
    # scan attention: the same weights, masked (the others only) or full (itself too)
    full = net(attention={"scan_attention": "full"})
    full.load_state_dict(base.state_dict())
    assert not close(h(full, x), h(base, x))
    # reflectance: channel 6 is read only when the encoder takes it (a change shared by every
    # point would be normalised away: change each point's)
    y = x.clone()
    y[..., 6] = torch.rand(y.shape[:-1], generator=torch.Generator().manual_seed(5))
    assert torch.equal(base(y), out)
    refl = net(encoder={"use_reflectance": True})
    assert refl.encoder.lift[0].in_channels == 4 and not close(h(refl, y), h(refl, x))
    # 9d rotation: 9 rotation features (Procrustes), still rigid
    r9 = net(decoder={"rotation": "9d"})
    R = r9(x)[:, 1:, :3, :3]
    assert r9.decoder.head.out_features == 12
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-5, rtol=0)
    # top-S: the 4 largest values of each channel are selected; the 4th moves the scan's vector
    t4 = net(attention={"top_s": 4})
    assert t4.select.in_features == 4 * 32
    feats = t4.point_attention(t4.encoder(x.reshape(12, 64, 7)[..., :6]))
    torch.testing.assert_close(t4.scan_features(x)[1], t4.select(top_s_select(feats, 4)).reshape(2, 6, -1))
    # no point attention: the encoder's embeddings go straight to the selection
    bare = net(attention={"point_layers": 0})
    assert isinstance(bare.point_attention, torch.nn.Identity)
    bare.load_state_dict(base.state_dict(), strict=False)
    assert not close(h(bare, x), h(base, x))
    # the encoder's normalisation: its modules, and a different function
    kinds = {"group": torch.nn.GroupNorm, "point": PointNorm, "none": torch.nn.Identity}
    for norm, kind in kinds.items():
        n = ext(encoder_norm=norm)
        assert isinstance(n.encoder.lift[1], kind) and isinstance(n.encoder.edges[0].post[0], kind), norm
        if norm != "group":
            n.load_state_dict(base.state_dict(), strict=False)
            assert not close(h(n, x), h(base, x)), norm
    # the decoder's difference input: zero for a stopped car, not for a moving one
    diff = ext(decoder_difference={"scale": 10.0})
    assert diff.decoder.mlp[0].in_features == 3 * 32
    seen = []
    diff.decoder.register_forward_hook(lambda m, args, o: seen.append(args[2]))
    stopped = x[:, :1].expand_as(x).clone()
    diff(stopped), diff(x)
    assert torch.equal(seen[0], torch.zeros_like(seen[0])) and seen[1].abs().min() > 0
    # incremental steps with the difference: each scan against the previous one
    inc = ext(decoder_steps="incremental", decoder_difference={"scale": 10.0})
    _, sel = inc.scan_features(x)
    seen.clear()
    inc.decoder.register_forward_hook(lambda m, args, o: seen.append(args[2]))
    inc(x)
    rms = sel[:, :-1].pow(2).mean(dim=-1, keepdim=True).sqrt()
    torch.testing.assert_close(seen[0], (sel[:, 1:] - sel[:, :-1]) / rms * 10.0)


def test_edgeconv_factorisation_equals_the_edge_tensor_conv():
    torch.manual_seed(1)
    layer = EdgeConv(5, 7, k=4).eval()
    x = torch.randn(3, 5, 20)
    Wa = layer.neighbour.weight[:, :, 0]
    Wb = layer.centre.weight[:, :, 0]
    # DGCNN's Conv2d on [x_j - x_i, x_i] with weights [W1, W2] = [Wa, Wb + Wa].
    W = torch.cat([Wa, Wb + Wa], dim=1)
    edges = torch.einsum("oc,ncmk->nomk", W, edge_features(x, knn(x, 4)))
    ref = layer.post(edges).max(dim=-1).values
    torch.testing.assert_close(layer(x), ref, atol=1e-5, rtol=1e-5)


def test_edgeconv_builds_its_graph_on_what_it_is_given():
    torch.manual_seed(2)
    layer = EdgeConv(5, 7, k=3).eval()
    x = torch.randn(2, 5, 16)
    xyz = torch.randn(2, 3, 16) * 10
    W = torch.cat(
        [layer.neighbour.weight[:, :, 0], layer.centre.weight[:, :, 0] + layer.neighbour.weight[:, :, 0]], dim=1
    )
    ref = layer.post(torch.einsum("oc,ncmk->nomk", W, edge_features(x, knn(xyz, 3)))).max(dim=-1).values
    torch.testing.assert_close(layer(x, xyz), ref, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(layer(x), ref)


def test_first_graph_on_xyz_sees_spatial_neighbours_only_in_the_first_layer():
    # Two scans with the same xyz whose normals differ: with the first graph on xyz the first
    # layer's neighbourhoods are the same, on the joined features they are not.
    a = scans(B=1, W=1)[0, 0]
    b = a.clone()
    b[:, 3:6] = torch.nn.functional.normalize(torch.randn(64, 3, generator=torch.Generator().manual_seed(9)), dim=-1)
    idx = {}
    for graph in ("features", "xyz"):
        encoder = ext(first_graph=graph).encoder
        seen = []
        hook = encoder.edges[0].register_forward_hook(lambda m, args, out, seen=seen: seen.append(args))
        for scan in (a, b):
            encoder(scan[None])
        hook.remove()
        idx[graph] = [knn(x if g is None else g, 8) for x, g in seen]
    assert torch.equal(idx["xyz"][0], idx["xyz"][1])
    assert torch.equal(idx["xyz"][0], knn(a[None, :, :3].transpose(1, 2), 8))
    assert not torch.equal(idx["features"][0], idx["features"][1])


def test_knn_includes_self_and_nearest():
    x = torch.tensor([[[0.0, 1.0, 5.0, 1.2]]])  # 4 points on a line, C=1
    idx = knn(x, 2)
    assert idx[0, 0].tolist() == [0, 1] and idx[0, 3].tolist() == [3, 1]


def test_top_s_selection():
    f = torch.tensor([[[1.0, 10.0], [3.0, 20.0], [2.0, 0.0]]])  # (N=1, M=3, D=2)
    assert top_s_select(f, 1).tolist() == [[3.0, 20.0]]
    assert top_s_select(f, 2).tolist() == [[3.0, 2.0, 20.0, 10.0]]


def test_config_rejects_bad_sizes():
    with pytest.raises(ValueError, match="encoder.embed_dim 30 is not divisible by attention.point_heads 4"):
        config(encoder={"embed_dim": 30})
    with pytest.raises(ValueError, match="encoder.k 64 must be smaller than sampling.num_points 64"):
        config(encoder={"k": 64})
    with pytest.raises(ValueError, match="extensions.cross_scan.k 65 exceeds sampling.num_points 64"):
        config(extensions={"cross_scan": {"k": 65}})
    with pytest.raises(ValueError, match="Extra inputs are not permitted"):
        config(extensions={"cross_points": 12})


def test_reference_scans_previous_and_first():
    assert reference_scans(6, 3, "previous").tolist() == [0, 0, 1, 3, 3, 4]
    assert reference_scans(6, 3, "first").tolist() == [0, 0, 0, 3, 3, 3]


def test_cross_edges_are_offsets_and_point_to_plane_residuals_to_the_nearest_reference_points():
    # A wall x = 10 sampled on a 1 m grid, normals towards the sensor (-x); the reference scan is
    # the same wall 0.3 m nearer (the car drove 0.3 m forward) and 0.2 m along it.
    yz = torch.stack(torch.meshgrid(torch.arange(5.0), torch.arange(4.0), indexing="ij"), -1).reshape(-1, 2)
    wall = torch.cat([torch.full((20, 1), 10.0), yz], dim=1)
    normals = torch.tensor([-1.0, 0, 0]).expand(20, 3)
    xyz = torch.stack([wall, wall + torch.tensor([-0.3, 0.2, 0.0])])  # scan 0: reference, scan 1
    e = cross_edges(xyz, torch.stack([normals, normals]), torch.tensor([0, 0]), k=2, scale=2.0)
    assert e.shape == (2, 20, 2, 11)
    first = e[1, :, 0]  # scan 1's nearest reference point: its own before the move
    torch.testing.assert_close(first[:, :3], torch.tensor([0.3, -0.2, 0.0]).expand(20, 3) / 2)
    # n . d: the 0.3 m the wall came nearer (over the scale), whichever neighbour along the wall
    torch.testing.assert_close(e[1, :, :, 3], torch.full((20, 2), -0.15))
    torch.testing.assert_close(e[1, :, :, 4], torch.full((20, 2), -0.15))
    torch.testing.assert_close(e[1, :, 0, 5:], torch.tensor([-1.0, 0, 0, -1, 0, 0]).expand(20, 6))
    assert (e[1, :, 1, :3].norm(dim=-1) > first[:, :3].norm(dim=-1)).all()  # nearest first
    torch.testing.assert_close(e[0, :, 0, :5], torch.zeros(20, 5))  # the reference in itself


def test_cross_scan_lets_a_scan_see_its_reference():
    x = scans()
    y = x.clone()
    y[:, 0, :, :3] += 0.5  # move the first scan's points; the selected vectors precede stage 2
    for mode, changed in ((None, [0]), ("previous", [0, 1]), ("first", [0, 1, 2, 3, 4, 5])):
        n = ext(cross_scan={"reference": mode} if mode else None)
        _, s_x = n.scan_features(x)
        _, s_y = n.scan_features(y)
        moved = [w for w in range(6) if not torch.allclose(s_x[:, w], s_y[:, w])]
        assert moved == changed, mode


def test_incremental_decoder_composes_its_steps_along_the_window():
    n = ext(decoder_steps="incremental")
    step = torch.from_numpy(make_se3(rotation_about_axis([0, 0, 1], 0.1), [1.0, 0.2, 0.0])).float()
    seen = {}

    def decoder(h, h_ref):
        seen["h"], seen["h_ref"] = h, h_ref
        return step.expand(*h.shape[:-1], 4, 4)

    n.decoder.forward = decoder
    x = scans()
    out = n(x)
    h, _ = n.scan_features(x)
    torch.testing.assert_close(seen["h"], h[:, 1:])
    torch.testing.assert_close(seen["h_ref"], h[:, :-1])  # scan k's step from scan k - 1
    want = torch.eye(4)
    for k in range(6):
        torch.testing.assert_close(out[:, k], want.expand(2, 4, 4), atol=1e-5, rtol=0)
        want = want @ step


def test_a_denser_cross_scan_reference():
    cfg = config(extensions={"cross_scan": {"reference": "previous", "reference_points": 96}})
    assert (cfg.reference_points, config().reference_points) == (96, 0)
    n = ext(cross_scan={"reference": "previous", "reference_points": 96}, mean_pool=True)
    ref = scans(M=96)
    x = ref[:, :, :64]
    moved = ref.clone()
    moved[:, 2, 64:, :3] += 0.5  # scan 2's reference rows only: what scan 3 looks into
    _, s_x = n.scan_features(x, ref)
    _, s_y = n.scan_features(x, moved)
    assert [w for w in range(6) if not torch.allclose(s_x[:, w], s_y[:, w])] == [3]
    assert n(x, ref).shape == (2, 6, 4, 4)
    # the reference is required by a model that reads one ...
    with pytest.raises(ValueError) as exc:
        n(x)
    assert str(exc.value) == ("the model reads a cross-scan reference of 96 points a scan; "
                              "pass reference (hapose.model.ScanSampler samples it)")
    # ... and a model without a denser one looks into the scans' own input points
    own = ext(cross_scan={"reference": "previous"})
    torch.testing.assert_close(own.scan_features(x)[1], own.scan_features(x, x)[1])
    with pytest.raises(
        ValueError, match="extensions.cross_scan.reference_points 32 is fewer than sampling.num_points 64"
    ):
        config(extensions={"cross_scan": {"reference_points": 32}})


def test_mean_pooling_joins_the_mean_over_the_points():
    n = ext(mean_pool=True)
    x = scans()
    feats = n.point_attention(n.encoder(x.reshape(12, 64, 7)[..., :6]))
    want = n.select(torch.cat([feats.max(dim=1).values, feats.mean(dim=1)], dim=-1)).reshape(2, 6, -1)
    torch.testing.assert_close(n.scan_features(x)[1], want)
