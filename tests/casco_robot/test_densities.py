"""Density priors: every category of the label table has one, read the way the label table reads a
label, and the generated families' categories get their true bulk density."""

import numpy as np
import pytest

from casco_robot.densities import DEFAULT_DENSITY, DENSITIES, density_category, density_of
from casco_robot.scenarios import CATEGORIES
from risk.labels import LabelTable


def test_every_label_table_category_and_phrase_resolves_to_the_same_category():
    table = LabelTable.load()
    for cat in table.categories:
        assert cat.name in DENSITIES, f"no density for label-table category {cat.name!r}"
        for phrase in (cat.name, *cat.synonyms):
            assert density_category(phrase) == cat.name, phrase
    assert set(DENSITIES) == {c.name for c in table.categories}
    for name, prior in DENSITIES.items():
        assert 10.0 <= prior.density <= 3000.0 and prior.source, name
        assert set(prior.synonyms) == set(table.category(name).synonyms), name


@pytest.mark.parametrize(
    "label, category",
    [
        ("lemon", "fruit"),
        ("Lemons", "fruit"),
        ("bread loaf", "bread"),
        ("bread_3", "bread"),
        ("food can", "food can"),
        ("tomato soup can", "food can"),
        ("milk carton", "milk carton"),
        ("cereal box", "cereal box"),
        ("glass of water", "glass of water"),
        ("ceramic vase", "vase"),
    ],
)
def test_household_labels_name_their_category(label, category):
    assert density_category(label) == category
    assert density_of(label) != DEFAULT_DENSITY


def test_unknown_labels_get_the_default():
    assert density_category("unknown") is None
    assert density_of("unknown") == DEFAULT_DENSITY
    assert density_of("lemon", {"lemon": 900.0}) == 900.0  # a table's own entry wins


def test_generated_categories_get_their_mass_over_their_volume():
    for c in CATEGORIES:
        vol = 8 * np.prod(c.size) if c.kind == "box" else np.pi * c.size[0] ** 2 * 2 * c.size[1]
        true = c.mass / vol
        tol = 0.1 if c.label == "milk carton" else 0.03  # a gable-top carton's enclosing box is larger
        assert density_of(c.label) == pytest.approx(true, rel=tol), c.label
