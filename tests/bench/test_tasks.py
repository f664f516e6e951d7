"""The frozen task files: they load, their seed lists are disjoint, and bad files are refused."""

import json

import pytest

from baselines.bench import tasks as T

TRACK_A = {"nominal-v1", "random-disturbance-v1", "plant-mismatch-v1", "mismatch-noise-v1", "link-delay-v1",
           "dropout-v1", "switching-graph-v1", "figure-eight-v1", "team16-v1"}


def test_track_a_holds_the_home_ground_tasks():
    assert set(T.task_ids("A")) == TRACK_A


@pytest.mark.parametrize("tid", sorted(TRACK_A))
def test_task_builds_its_env(tid):
    task = T.load_task(tid)
    cfg = task.config()
    assert cfg.control_dt == task.env["control_dt"]
    assert cfg.n_robots == task.env["n_robots"]
    assert cfg.max_cycles * cfg.control_dt == pytest.approx(task.horizon)
    assert list(cfg.tau_max) == task.env["tau_max"]
    assert cfg.arena_radius == 50.0  # evaluation: the env's default arena, whatever training uses
    assert T.load_task(tid).config("train").arena_radius == task.training["env_kwargs"].get("arena_radius", 50.0)
    splits = {s: set(task.seeds(s)) for s in T.SPLITS}
    assert len(splits["test"]) == 100 and len(splits["validation"]) == 32
    assert not (splits["test"] & splits["validation"]) and not (splits["train"] & (splits["test"] | splits["validation"]))


def _write(tmp_path, monkeypatch, data, name=None):
    monkeypatch.setattr(T, "TASKS_DIR", str(tmp_path))
    (tmp_path / f"{name or data['id']}.json").write_text(json.dumps(data))


def _nominal():
    return json.loads(json.dumps(T.load_task("nominal-v1").to_dict()))


def test_unknown_key_is_refused(tmp_path, monkeypatch):
    d = _nominal()
    d["horizn"] = 3
    _write(tmp_path, monkeypatch, d)
    with pytest.raises(ValueError, match="unknown keys.*horizn"):
        T.load_task("nominal-v1")


def test_overlapping_seed_lists_are_refused(tmp_path, monkeypatch):
    d = _nominal()
    d["seeds"]["validation"]["start"] = d["seeds"]["test"]["start"] + 10
    _write(tmp_path, monkeypatch, d)
    with pytest.raises(ValueError, match="overlap"):
        T.load_task("nominal-v1")


def test_test_split_has_100_episodes(tmp_path, monkeypatch):
    d = _nominal()
    d["seeds"]["test"]["count"] = 10
    _write(tmp_path, monkeypatch, d)
    with pytest.raises(ValueError, match="seeds.test.count must be 100"):
        T.load_task("nominal-v1")


def test_duplicate_keys_are_refused(tmp_path, monkeypatch):
    text = json.dumps(_nominal())
    monkeypatch.setattr(T, "TASKS_DIR", str(tmp_path))
    (tmp_path / "nominal-v1.json").write_text(text[:-1] + ', "track": "B"}')
    with pytest.raises(ValueError, match="duplicate keys.*track"):
        T.load_task("nominal-v1")


def test_file_name_and_id_must_agree(tmp_path, monkeypatch):
    _write(tmp_path, monkeypatch, _nominal(), name="nominal-v2")
    with pytest.raises(ValueError, match="file name says 'nominal-v2'"):
        T.load_task("nominal-v2")


def test_unknown_task_names_its_versions():
    with pytest.raises(ValueError, match=r"versions of it: \['nominal-v1'\]"):
        T.load_task("nominal-v9")
    with pytest.raises(ValueError, match="not a task id"):
        T.load_task("../../etc/passwd")
