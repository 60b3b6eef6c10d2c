"""The decluttering loop: records that add up, protocols, determinism, resuming, reset wiring and clear errors."""

import dataclasses
import json

import numpy as np
import pytest
import trimesh

import configs
from configs import InputError
from evonerf.cli import main
from evonerf.config import Config
from evonerf.declutter import loop
from evonerf.declutter.loop import pick_grasp, reset_boxes, run_round, steps_per_frame
from evonerf.declutter.methods import Method, OraclePerception, build_method
from evonerf.declutter.report import heightmap_markdown
from evonerf.declutter.run import plan_rounds, read_records, run_declutter
from evonerf.declutter.table import SimTable
from evonerf.planners import AnalyticPlanner
from radnet.heightmap import HeightmapSpec, TopDownGrasp
from radnet.model import RadNet, save

TINY = {
    "trajectory": {"n_views": 4, "width_px": 32, "height_px": 18},
    "render": {"spp": 1},
    "heightmap": {"size_px": 64, "metres_per_px": 0.009},
    "radnet": {"location_widths": [2, 4], "rotation_widths": [2, 2, 2, 2]},
    "nerf": {
        "grid_resolution": 16,
        "rays_per_batch": 128,
        "max_samples_per_batch": 4096,
        "tv_points": 64,
        "tv_weight": 0.0,
        "background": "black",
        "marching_steps": 128,
        "cone_angle": 0.04,  # Evo-NeRF's coarse steps: 40 steps of 128 rays find the sphere
        "grid_warmup_steps": 4,
    },
    "planner": {"analytic": {"max_candidates": 4000, "n_refine": 8}, "min_confidence": 0.0},  # an untrained net
    "declutter": {
        "nerf_step_s": 0.25,
        "frame_interval_s": 0.5,
        "early_stop_every": 2,
        "early_stop_min_frames": 2,
        "early_stop_min_views": 2,
        "n_scenes": 1,
        "n_objects": 2,
        "pictures": False,
    },
}


def _config(**declutter) -> Config:
    data = configs.merge(configs.load_preset("cpu"), TINY)
    data = configs.merge(data, {"declutter": declutter})
    return configs.from_dict(Config, data)


def _untimed(records: list[dict]) -> list[dict]:
    """Records without their compute seconds, the one field a rerun may change."""
    return [{k: v for k, v in r.items() if k != "compute_s"} for r in records]


@pytest.fixture(scope="module")
def net():
    return RadNet(_config().radnet)


def _box() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(0.02, 0.02, 0.08)).apply_translation((0.0, 0.0, 0.04))


def _analytic_oracle(name, config, net, seed, table=None, labels=None):
    """Ground-truth heights and the analytic planner: real parts that lift boxes, so rounds have successes."""
    method = build_method("oracle", config, net, seed)
    spec = HeightmapSpec.from_config(config.heightmap)
    return Method(name, OraclePerception(config, spec), AnalyticPlanner.from_config(config), method.judge)


def _check_adds_up(grasps, rounds, summary):
    for r in rounds:
        mine = [g for g in grasps if (g["method"], g["capture"], g["scene"]) == (r["method"], r["capture"], r["scene"])]
        assert [g["attempt"] for g in mine] == list(range(r["attempts"]))
        assert r["successes"] == r["cleared"] == sum(g["success"] for g in mine)
        assert r["cleared_all"] == (r["cleared"] == r["n_objects"])
        assert r["frames_captured"] == sum(g["frames_captured"] for g in mine)
        assert r["nerf_steps"] == sum(g["nerf_steps"] for g in mine)
    for method, m in summary.items():
        mg = [g for g in grasps if g["method"] == method]
        mr = [r for r in rounds if r["method"] == method]
        executed = [g for g in mg if g["grasp"] is not None]
        assert m["grasps"] + m["no_grasp"] == len(mg) and m["grasps"] == len(executed)
        assert m["success_rate"] == pytest.approx(sum(g["success"] for g in executed) / len(executed))
        assert m["coverage"] == pytest.approx(sum(r["covered"] for r in mr) / sum(r["n_objects"] for r in mr))
        assert m["cleared_rate"] == pytest.approx(sum(r["cleared"] for r in mr) / sum(r["n_objects"] for r in mr))


def test_boxes_are_cleared_and_the_records_add_up(tmp_path, net, monkeypatch):
    monkeypatch.setattr(loop, "build_method", _analytic_oracle)
    config = _config(methods=("oracle",), n_objects=2, scene_type="packed")
    summary = run_declutter(config, net, tmp_path, meshes={"box": _box()}, progress=False)
    grasps, rounds = read_records(tmp_path)
    assert len(rounds) == 1 and rounds[0]["end"] == "cleared" and rounds[0]["cleared"] == 2
    assert all(g["object_kind"] == "box" for g in grasps)
    # each attempt scores its heightmap (here the truth) over the objects still on the table, one by one
    assert [[o["kind"] for o in g["heightmap_objects"]] for g in grasps] == [["box", "box"], ["box"]]
    assert all(o["median_error_m"] == o["crest_error_m"] == 0.0 for g in grasps for o in g["heightmap_objects"])
    _check_adds_up(grasps, rounds, summary)
    assert json.loads((tmp_path / "metrics.json").read_text())["oracle"]["no_capture"]["grasps"] == len(grasps)
    assert [o["covered"] for o in rounds[0]["objects"]] == [True, True]  # each box has a label that holds
    assert "| box |" in (tmp_path / "summary.md").read_text()


def test_table_5_sums_up_what_the_captured_heightmaps_read_of_each_kind():
    def attempt(method, capture, frames, *objects):
        keys = ("kind", "resting", "median_error_m", "crest_error_m")
        return {
            "method": method,
            "capture": capture,
            "frames_captured": frames,
            "heightmap_objects": [dict(zip(keys, o)) for o in objects],
        }

    tumbler_filled, bulb_seen_through = ("tumbler", "upright", 0.06, -0.002), ("lightbulb", "side", -0.05, -0.06)
    grasps = [
        attempt("evonerf", "full", 52, tumbler_filled, bulb_seen_through),
        attempt("evonerf", "full", 52, ("tumbler", "upright", 0.08, 0.0)),
        attempt("evonerf", "early", 8, bulb_seen_through),
        attempt("oracle", "none", 0, ("tumbler", "upright", 0.0, 0.0)),  # no capture: no column
    ]
    rounds = [{"method": m, "capture": c} for m, c in (("evonerf", "full"), ("evonerf", "early"), ("oracle", "none"))]
    lines = heightmap_markdown(grasps, rounds)
    assert lines[3] == "| object | evonerf (full capture) | evonerf (early stop) |"
    assert lines[5:] == [
        "| lightbulb side | -5.0 / -6.0 (1) | -5.0 / -6.0 (1) |",
        "| tumbler upright | +7.0 / -0.1 (2) | – |",
    ]
    assert heightmap_markdown(grasps[3:], rounds[2:]) == []


@pytest.mark.parametrize("protocol", ["evonerf", "vgn"])
def test_protocols_end_rounds_as_they_say(net, protocol):
    config = _config(protocol=protocol, n_objects=3)
    grasps, record = run_round(config, net, "oracle", "none", 0)
    failures = [not g["success"] for g in grasps]
    if record["end"] == "no_grasp":  # nothing planned on an unchanged table: the oracle's plan would not change
        assert grasps[-1]["grasp"] is None and all(g["grasp"] is not None for g in grasps[:-1])
    elif protocol == "evonerf":
        assert record["attempts"] == 3 or record["end"] == "cleared"
    else:
        assert record["end"] == "cleared" or failures[-2:] == [True, True]
        assert not any(failures[i] and failures[i + 1] for i in range(len(failures) - 2))
    assert record["cleared"] == sum(g["success"] for g in grasps)


def test_same_seed_gives_the_same_records(tmp_path, net):
    config = _config(methods=("scratch", "rgbd"), captures=("early",), n_objects=1)
    runs = []
    for name in ("a", "b"):
        run_declutter(config, net, tmp_path / name, progress=False)
        grasps, rounds = read_records(tmp_path / name)
        runs.append(_untimed(grasps + rounds))
    assert runs[0] == runs[1]
    scratch = [r for r in runs[0] if r["method"] == "scratch" and "attempt" in r]
    assert all(r["nerf_steps"] == r["frames_captured"] * steps_per_frame(config) for r in scratch)
    assert all(1 <= r["frames_captured"] <= 4 for r in scratch)


def test_early_stop_waits_for_enough_views_and_an_evolving_nerf_keeps_them(net):
    # every check confident: each pass stops at its first check, which waits for 3 frames held in all
    config = _config(
        early_stop_every=1, early_stop_min_frames=1, early_stop_min_views=3, early_stop_confidence=0.0, n_objects=2
    )
    evolving, _ = run_round(config, net, "evonerf", "early", 0)
    assert [g["frames_captured"] for g in evolving] == [3, 1]  # the second pass stands on the first's frames too
    scratch, _ = run_round(config, net, "scratch", "early", 0)
    assert [g["frames_captured"] for g in scratch] == [3, 3]


def test_a_short_capture_trains_up_to_min_pass_steps_before_planning(net):
    config = _config(min_pass_steps=20, n_objects=1)  # 4 frames give 8 steps on the clock
    grasps, _ = run_round(config, net, "scratch", "full", 0)
    assert [g["nerf_steps"] for g in grasps] == [20] * len(grasps)
    config = _config(min_pass_steps=5, n_objects=1)  # fewer than the clock gives: the clock's
    grasps, _ = run_round(config, net, "scratch", "full", 0)
    assert [g["nerf_steps"] for g in grasps] == [4 * steps_per_frame(config)] * len(grasps)


def test_a_killed_run_resumes_and_a_changed_config_is_refused(tmp_path, net):
    config = _config(methods=("oracle", "rgbd"), captures=("full",), n_objects=1)
    run_declutter(config, net, tmp_path, progress=False)
    complete = read_records(tmp_path)
    lines = (tmp_path / "rounds.jsonl").read_text().splitlines()
    (tmp_path / "rounds.jsonl").write_text(lines[0] + "\n" + lines[1][:20])  # killed while writing round 2
    run_declutter(config, net, tmp_path, progress=False)
    resumed = read_records(tmp_path)
    assert _untimed(resumed[0]) == _untimed(complete[0]) and _untimed(resumed[1]) == _untimed(complete[1])
    with pytest.raises(InputError, match="different config"):
        run_declutter(_config(methods=("oracle", "rgbd"), captures=("full",), n_objects=2), net, tmp_path)


def test_a_run_grows_by_more_scenes_and_keeps_its_rounds(tmp_path, net):
    one = _config(methods=("oracle",), captures=("full",), n_objects=1)
    two = _config(methods=("oracle",), captures=("full",), n_objects=1, n_scenes=2)
    run_declutter(one, net, tmp_path / "grown", progress=False)
    first = read_records(tmp_path / "grown")[1]
    run_declutter(two, net, tmp_path / "grown", progress=False)
    run_declutter(two, net, tmp_path / "whole", progress=False)
    grown, whole = read_records(tmp_path / "grown")[1], read_records(tmp_path / "whole")[1]
    assert grown[0]["compute_s"] == first[0]["compute_s"]  # scene 0 was not run again
    assert _untimed(grown) == _untimed(whole) and len(whole) == 2
    with pytest.raises(InputError, match="2 scenes"):
        run_declutter(one, net, tmp_path / "grown")


def test_reset_boxes_cover_the_removed_object_with_the_jaws_and_both_places_of_a_moved_one():
    config = _config()
    m, top, below = config.evolve.reset_margin_m, config.evolve.reset_height_m, config.evolve.reset_below_m
    box = np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]])
    moved = box + [0.05, 0.0, 0.0]
    before = {1: box, 2: box + 0.3, 3: box - 0.3}
    after = {2: box + 0.3 + 0.004, 3: moved - 0.3}  # 2 moved less than moved_tolerance_m
    grasp = TopDownGrasp(0.05, 0.05, 0.05, 0.0, 0.2)  # jaws open to x = -0.05 and 0.15
    got = reset_boxes(before, after, config, grasp)
    assert len(got) == 3
    np.testing.assert_allclose(got[0][0], [-0.05 - m, -m, -below])
    np.testing.assert_allclose(got[0][1], [0.15 + m, 0.1 + m, top])
    np.testing.assert_allclose(got[1][0], [-0.3 - m, -0.3 - m, -below])
    np.testing.assert_allclose(got[2][1], [0.15 - 0.3 + m, 0.1 - 0.3 + m, top])
    assert reset_boxes(before, before, config, grasp) == []


def test_a_grasp_that_failed_on_an_unchanged_table_is_not_tried_again():
    planned = [TopDownGrasp(x, 0.0, 0.02, 0.0, 0.06, conf) for x, conf in ((0.0, 0.9), (0.01, 0.8), (0.05, 0.7))]
    assert pick_grasp(planned, [], 0.02) is planned[0]
    assert pick_grasp(planned, [planned[0]], 0.02) is planned[2]  # its 1 cm neighbour is the same grasp
    assert pick_grasp(planned, [planned[0], planned[2]], 0.02) is planned[0]  # all tried: the best again
    assert pick_grasp([], [planned[0]], 0.02) is None


def test_a_pile_settles_on_the_table():
    config = _config(scene_type="pile")
    table = SimTable(7, 3, config.scene, config.render, config.sim, config.grasps.gripper, config.declutter)
    try:
        lows = [lo[2] for lo, _ in table.boxes().values()]
        assert len(lows) == 3 and min(lows) > -0.01 and max(lows) < 0.2
    finally:
        table.close()


def test_bad_inputs_are_clear_errors(tmp_path):
    with pytest.raises(InputError, match="unknown method"):
        plan_rounds(_config(methods=("dexnet",)))
    with pytest.raises(InputError, match="nerf_step_s"):
        steps_per_frame(_config(nerf_step_s=0.0))
    (tmp_path / "meshes").mkdir()
    base = ["declutter", "--out", str(tmp_path / "run"), "--no-progress", "--scenes", "1", "--objects", "1"]
    missing = base + ["--checkpoint", str(tmp_path / "none.ckpt")]
    assert main(missing) == 2
    empty = base + ["--objects-dir", str(tmp_path / "meshes")]
    assert main(empty) == 2


def test_missing_checkpoint_and_empty_objects_folder_messages(tmp_path, capsys):
    (tmp_path / "meshes").mkdir()
    base = ["declutter", "--out", str(tmp_path / "run"), "--no-progress"]
    main(base + ["--checkpoint", str(tmp_path / "none.ckpt")])
    assert "none.ckpt does not exist" in capsys.readouterr().err
    main(base + ["--objects-dir", str(tmp_path / "meshes")])
    assert "contains no" in capsys.readouterr().err


def test_cli_runs_a_tiny_round_with_pictures(tmp_path, net, capsys, caplog):
    config_file = tmp_path / "tiny.yaml"
    configs.atomic_write(config_file, json.dumps(configs.merge(TINY, {"declutter": {"pictures": True}})))
    save(net, tmp_path / "net.ckpt")
    out = tmp_path / "run"
    argv = ["declutter", "--config", str(config_file), "--checkpoint", str(tmp_path / "net.ckpt"), "--out", str(out)]
    argv += ["--methods", "oracle", "--scenes", "1", "--objects", "1", "--no-progress"]
    assert main(argv) == 0
    grasps, rounds = read_records(out)
    assert len(rounds) == 1 and all((out / g["picture"]).is_file() for g in grasps)
    assert (out / "rates.png").is_file() and (out / "summary.md").is_file()
    printed = capsys.readouterr().out
    assert "Cells are successes / grasps executed" in printed and "oracle: Rad-Net on the ground-truth" in printed
    with caplog.at_level("INFO"):
        assert main(argv) == 0  # a rerun of a complete run says so
    assert "already holds all 1 rounds: nothing was run" in caplog.text


def test_d3_scene_has_three_glasses_each_way_on_the_table():
    from evonerf.declutter.d3 import d3_scene

    scene, poses = d3_scene(np.random.default_rng(0))
    assert poses.count("upside_down") == 3 and poses.count("upright") == 3
    for obj, pose in zip(scene.objects, poses, strict=True):
        lo, hi = obj.world_mesh().bounds
        assert abs(lo[2]) < 1e-9
        assert (obj.T_world_obj[2, 2] < 0) == (pose == "upside_down")
        assert (obj.T_world_obj[1, 3] > 0) == (pose == "upside_down")
    boxes = [o.world_mesh().bounds for o in scene.objects]
    assert all(
        a[1][0] < b[0][0] or b[1][0] < a[0][0] or a[1][1] < b[0][1] or b[1][1] < a[0][1]
        for i, a in enumerate(boxes)
        for b in boxes[i + 1 :]
    )


class _AnalyticTable:
    """The NeRF tests' exact sphere-on-a-checkered-table scene as a table the loop can photograph."""

    def __init__(self):
        self.sphere = True

    def render(self, camera, seed):
        from nerf_scenes import render_view

        return render_view(camera, with_sphere=self.sphere)[0]


@pytest.mark.slow
def test_a_removed_object_renders_as_empty_table_after_the_reset_and_a_few_frames():
    from nerf_scenes import SPHERE_CENTRE, SPHERE_RADIUS, fitted_sphere_nerf

    from evonerf.declutter.methods import NeRFPerception

    trainer, new_cameras = fitted_sphere_nerf()  # the first pass's NeRF of the sphere, shared with test_evolve
    config = dataclasses.replace(Config(), nerf=trainer.config)
    spec = HeightmapSpec(24, 0.01)
    x, y = spec.pixel_centres_world()
    under = np.hypot(x - SPHERE_CENTRE[0], y - SPHERE_CENTRE[1]) < 0.5 * SPHERE_RADIUS
    table, perception = _AnalyticTable(), NeRFPerception(config, spec, seed=0, evolving=True)
    perception.trainer = trainer
    assert np.nanmedian(perception.heightmap(table)[under]) > SPHERE_RADIUS  # the sphere's top is 0.16 m up
    before = {1: np.stack([SPHERE_CENTRE - SPHERE_RADIUS, SPHERE_CENTRE + SPHERE_RADIUS])}
    table.sphere = False  # grasped and lifted away
    perception.after_grasp(None, True, reset_boxes(before, {}, config))
    perception.begin_pass()
    for camera in new_cameras:
        perception.observe(table, camera, camera.T_world_cam, 0)
    perception.train(300)
    assert np.nanmedian(np.abs(perception.heightmap(table)[under])) < 0.02  # the table, not the sphere's ghost


def test_sixdof_gt_grasps_boxes_in_6dof_and_records_its_coverage(tmp_path, net):
    """The 6-DoF path end to end: true-depth cloud, candidates, a (tiny, untrained) scorer, pybullet."""
    from sixdof.network import SixDofNet
    from sixdof.network import save as save_sixdof

    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    checkpoint = save_sixdof(SixDofNet(_config().sixdof), tmp_path / "sixdof.ckpt")
    config = _config(methods=("sixdof_gt",), captures=("full",), n_objects=2)
    config.trajectory = dataclasses.replace(config.trajectory, n_views=12, width_px=160, height_px=90)
    config.sixdof = dataclasses.replace(config.sixdof, checkpoint=str(checkpoint), min_confidence=0.0)
    summary = run_declutter(config, net, tmp_path / "run", meshes={"box": _box()}, progress=False)
    grasps, rounds = read_records(tmp_path / "run")
    _check_adds_up(grasps, rounds, summary)
    executed = [g for g in grasps if g["grasp"] is not None]
    assert executed and all(np.asarray(g["grasp"]["T_world_grasp"]).shape == (4, 4) for g in executed)
    assert [o["covered_sixdof"] for o in rounds[0]["objects"]] == [True, True]  # a post has 6-DoF grasps that hold
    assert summary["sixdof_gt"]["coverage_sixdof"] == 1.0
    assert "Table 4" in (tmp_path / "run" / "summary.md").read_text()
