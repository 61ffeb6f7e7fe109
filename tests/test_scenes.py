import json

import pytest
import torch

from safegil_data.scenes import (
    Obstacle,
    Scene,
    SceneBatch,
    SceneError,
    cylinder_margin,
    load_scene,
    save_scene,
)


def test_round_trip_through_json(tmp_path, four_cylinders):
    path = save_scene(four_cylinders, tmp_path / "s.json")
    assert load_scene(path) == four_cylinders


def test_shipped_default_scene_loads():
    from pipelines.verify import default_scene_path

    scene = load_scene(default_scene_path())
    assert len(scene.obstacles) >= 1 and scene.bounds is not None


@pytest.mark.parametrize(("text", "fragment"), [
    ("{", "not valid JSON"),
    ("[]", "top level must be a JSON object"),
    ('{"bounds": [[0, 1], [0, 1]]}', "missing top-level 'obstacles'"),
    ('{"obstacles": {"x": 1}}', "'obstacles' must be a list"),
    ('{"obstacles": [{"x": 1, "y": 2}]}', "obstacles[0]"),
    ('{"obstacles": [{"x": 1, "y": 2, "radius": -1}]}', "radius=-1"),
    ('{"obstacles": [{"x": "a", "y": 2, "radius": 1}]}', "x='a'"),
    ('{"obstacles": [], "bounds": [[1, 0], [0, 1]]}', "min < max"),
    ('{"obstacles": [], "bounds": [0, 1]}', "bounds="),
])
def test_malformed_scene_files_give_a_clear_error(tmp_path, text, fragment):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(SceneError) as err:
        load_scene(path)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_missing_scene_file():
    with pytest.raises(SceneError, match="does not exist"):
        load_scene("/nonexistent/scene.json")


def test_unknown_keys_are_kept(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"obstacles": [{"x": 0, "y": 0, "radius": 1}], "friction": 0.3}))
    assert load_scene(path).to_dict()["friction"] == 0.3


def test_margin_at_known_points():
    scenes = SceneBatch.from_scenes([Scene((Obstacle(0.0, 0.0, 1.0), Obstacle(5.0, 0.0, 0.5)))])
    points = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, -3.0], [5.0, 0.25], [3.0, 0.0]]])
    expected = torch.tensor([[-1.0, 0.0, 1.0, 2.0, -0.25, 1.5]])
    torch.testing.assert_close(cylinder_margin(points, scenes), expected)


def test_padded_batch_equals_each_scene_alone(gen):
    scenes = [Scene((Obstacle(1.0, 1.0, 0.5),)),
              Scene((Obstacle(-1.0, 2.0, 0.3), Obstacle(2.0, -2.0, 1.0), Obstacle(0.0, 0.0, 0.2)))]
    points = torch.randn(2, 7, 5, 2, generator=gen) * 3  # (B, ..., 2)
    batched = cylinder_margin(points, SceneBatch.from_scenes(scenes))
    for b, scene in enumerate(scenes):
        alone = cylinder_margin(points[b:b + 1], SceneBatch.from_scenes([scene]))
        torch.testing.assert_close(batched[b:b + 1], alone)


def test_no_obstacles_means_infinite_margin():
    margin = cylinder_margin(torch.zeros(1, 3, 2), SceneBatch.from_scenes([Scene(())]))
    assert torch.isinf(margin).all() and (margin > 0).all()


def test_obstacle_validation():
    with pytest.raises(SceneError, match="radius"):
        Obstacle(0.0, 0.0, 0.0)


def test_every_shipped_scene_loads_and_is_free_at_its_starts():
    from importlib import resources

    from safegil_data.registry import make_system

    folder = resources.files("safegil_data") / "assets" / "scenes"
    paths = sorted(str(p) for p in folder.iterdir() if str(p).endswith(".json"))
    assert len(paths) >= 4
    for path in paths:
        scene = load_scene(path)
        system_name = scene.name.split("_")[0]
        if system_name in ("quadrotor", "unicycle"):
            system = make_system(system_name)
            starts = torch.from_numpy(system.evaluation_starts(scene, 100))
            assert (system.margin(starts[None], SceneBatch.from_scenes([scene]))[0] > 0.1).all(), path
