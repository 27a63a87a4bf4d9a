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
