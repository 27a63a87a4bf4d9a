"""The family lists in code agree with the family files (one place to add a family)."""

from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import prediction
from rspt_jax.sim import scenes


def test_unseen_list_is_the_unseen_files_and_the_train_family_the_train_file():
    splits = {name: scenes.load_family(name).split for name in scenes.available_families()}
    assert set(scenes.UNSEEN_FAMILIES) == {n for n, s in splits.items() if s == "unseen"}, \
        "a family file with split = 'unseen' is missing from scenes.UNSEEN_FAMILIES (or the reverse)"
    assert {n for n, s in splits.items() if s == "train"} == {scenes.TRAIN_FAMILY}
    # the other lists are this one (a family's evaluation seed is its index in FAMILY_ORDER,
    # so new families go at the end of UNSEEN_FAMILIES: the others keep their episodes)
    assert prediction.UNSEEN_FAMILIES is scenes.UNSEEN_FAMILIES
    assert E.FAMILY_ORDER == tuple(scenes.UNSEEN_FAMILIES) + (scenes.TRAIN_FAMILY,)


def test_the_training_variants_load_and_the_denser_rooms_are_denser():
    """scenes/families/curriculum/ holds training variants outside the family lists; the mid and
    dense rooms are the training room with about twice and three times its floor cover
    (docs/maps/scene_stats_rooms.json: 0.13 and 0.19 against 0.07 over 64 layouts; here 8 layouts
    each, so wide margins that still keep the three apart)."""
    import os

    from rspt_jax.evaluate.scene_stats import layout_coverage

    cur = os.path.join(scenes.FAMILIES_DIR, "curriculum")
    names = sorted(f[:-5] for f in os.listdir(cur) if f.endswith(".toml"))
    assert names == ["flexible_room_dense", "flexible_room_empty", "flexible_room_mid"]
    fams = {n: scenes.load_family(os.path.join(cur, n + ".toml")) for n in names}
    assert all(f.split == "train" and f.name not in scenes.available_families() for f in fams.values())
    room = scenes.load_family(scenes.TRAIN_FAMILY)
    for n in ("flexible_room_mid", "flexible_room_dense"):
        assert fams[n].arena == room.arena and fams[n].look == room.look, n
    dense, _ = layout_coverage(os.path.join(cur, "flexible_room_dense.toml"), 8)
    mid, _ = layout_coverage(os.path.join(cur, "flexible_room_mid.toml"), 8)
    plain, _ = layout_coverage(scenes.TRAIN_FAMILY, 8)
    assert 0.16 < dense < 0.25 and 0.10 < mid < 0.155 and 0.04 < plain < 0.09, (dense, mid, plain)


def test_a_shipped_name_resolves_from_any_folder_and_a_path_stays_a_path(tmp_path, monkeypatch):
    """Shipped families are named by their path under scenes/families without .toml (the training
    variants too: the recipes' rooms), the same on every machine and from every working folder;
    a path (with .toml, or a folder that ships no such file) is used as given."""
    import os

    from rspt_jax.evaluate import recipes
    from rspt_jax.evaluate import experiments as X

    monkeypatch.chdir(tmp_path)
    for name in (recipes.MID_ROOM, X.EMPTY_ROOM, "garage"):
        assert not os.path.isabs(name) and not name.endswith(".toml")
        path = scenes.family_path(name)
        assert os.path.isfile(path) and path == os.path.join(scenes.FAMILIES_DIR, name + ".toml")
        assert scenes.load_family(name).name == os.path.basename(name)
    (tmp_path / "curriculum").mkdir()
    assert scenes.family_path("curriculum/mine.toml") == "curriculum/mine.toml"
    assert scenes.family_path("curriculum") == os.path.join(scenes.FAMILIES_DIR, "curriculum.toml")
    assert scenes.family_path("mine/room") == "mine/room"  # no shipped file: a path, its error names it
