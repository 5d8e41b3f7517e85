"""Density priors per object category: the bulk density of the object as it stands on the table.

Perception completes an object into a closed body (a box, a cylinder or an extruded hull around
what the camera saw) and gives it ``mass = volume x density``. The density is therefore that of
the *filled* object over its enclosing body, not of its material: a bowl or a glass is mostly air
and light, a food can or a milk carton is nearly water, a round fruit fills two thirds of the
cylinder that encloses it. Each row says where its figure comes from: for the categories of the
generated scene families (``casco_robot.scenarios``) it is that category's mass over its
primitive's volume, so perception of those scenes gives their true masses; for the others a
typical item's mass over its enclosing volume.

The categories are those of the shipped risk label table (``risk/data/labels.toml``) with the
same synonyms, and a label is read the same way (lowercase, plurals reduced, the longest phrase
it contains, the last one on a tie): ``"lemon_2"`` is a fruit, ``"bread loaf"`` bread. The tests
check that every category and phrase of the label table resolves to the same category here.
"""

from __future__ import annotations

from dataclasses import dataclass

from casco_robot.label_words import normalize_label

DEFAULT_DENSITY = 400.0  # kg/m^3 for a label no category names (a guess between hollow and full things)


@dataclass(frozen=True)
class DensityPrior:
    """Bulk density (kg/m^3 of the enclosing body) of a category, why, and other words for it."""

    density: float
    source: str
    synonyms: tuple[str, ...] = ()


def _d(density: float, source: str, *synonyms: str) -> DensityPrior:
    return DensityPrior(density, source, synonyms)


DENSITIES: dict[str, DensityPrior] = {
    # ------------------------------------------------------------ generated families (mass / primitive)
    "cardboard box": _d(
        270.0, "scenarios: 0.15 kg in 8 x 7 x 10 cm", "box", "carton", "cardboard", "shipping box", "empty box"
    ),
    "sponge": _d(90.0, "scenarios: 20 g in 9 x 6 x 4 cm", "kitchen sponge", "scrubber", "foam"),
    "plastic bottle": _d(
        590.0,
        "scenarios: 0.3 kg in a 6 x 18 cm cylinder (a part-full 0.5 l bottle)",
        "water bottle",
        "pet bottle",
        "squeeze bottle",
    ),
    "book": _d(
        700.0,
        "scenarios: 0.4 kg in 14 x 10 x 4 cm; paper is 0.7-1.2 g/cm^3",
        "notebook",
        "paperback",
        "hardcover",
        "magazine",
        "binder",
    ),
    "soda can": _d(
        850.0,
        "scenarios: 0.35 kg in a 6.6 x 12 cm cylinder (330 ml full)",
        "can",
        "drink can",
        "beer can",
        "soft drink",
        "coke can",
        "aluminum can",
        "aluminium can",
    ),
    "bowl": _d(
        450.0,
        "scenarios: 0.3 kg ceramic bowl in a 12 x 6 cm cylinder (empty, mostly air)",
        "ceramic bowl",
        "soup bowl",
        "dish",
    ),
    "mug": _d(
        600.0,
        "scenarios: 0.3 kg in an 8 x 10 cm cylinder (empty ceramic mug)",
        "ceramic mug",
        "coffee mug",
        "tea cup",
        "teacup",
        "cup",
    ),
    "glass bottle": _d(
        600.0,
        "scenarios: 0.5 kg in a 7 x 22 cm cylinder (part-full wine bottle)",
        "wine bottle",
        "beer bottle",
        "bottle of wine",
        "liquor bottle",
        "bottle",
    ),
    "wine glass": _d(
        250.0,
        "scenarios: 0.15 kg in a 7 x 16 cm cylinder (empty stemmed glass)",
        "glass",
        "drinking glass",
        "tumbler",
        "champagne glass",
        "glass cup",
    ),
    "tissue box": _d(
        65.0,
        "scenarios: 0.12 kg in 12 x 12 x 13 cm",
        "tissues",
        "kleenex",
        "paper towel",
        "paper towel roll",
        "toilet paper",
    ),
    "food can": _d(
        800.0,
        "scenarios: 0.40 kg in a 7.6 x 11 cm cylinder (a 400 g tin of food with headspace)",
        "tin can",
        "canned food",
        "soup can",
        "tin",
    ),
    "plastic cup": _d(36.0, "scenarios: 20 g in an 8 x 11 cm cylinder (empty)", "paper cup", "disposable cup"),
    "milk carton": _d(
        1000.0,
        "1 l of milk (1.03 kg) + 30 g carton: 1100 over a 7 x 7 x 19.5 cm box (scenarios), 940 with a gable top's 3.5 cm ridge in the enclosing box",
        "juice carton",
        "juice box",
        "carton of milk",
        "milk",
    ),
    "glass of water": _d(
        680.0,
        "scenarios: 0.35 kg in a 7.4 x 12 cm cylinder (250 ml of water in a tumbler)",
        "glass of juice",
        "glass of milk",
        "full glass",
    ),
    "vase": _d(
        450.0,
        "scenarios: 0.7 kg ceramic vase in a 10 x 20 cm cylinder (empty)",
        "glass vase",
        "flower vase",
        "ceramic vase",
    ),
    "candle": _d(
        900.0,
        "scenarios: 0.35 kg pillar candle in a 7 x 10 cm cylinder; paraffin is 0.9 g/cm^3",
        "lit candle",
        "tea light",
        "oil lamp",
    ),
    "medicine bottle": _d(
        660.0, "scenarios: 80 g in a 4.4 x 8 cm cylinder", "pill bottle", "medication", "medicine", "pills"
    ),
    "cleaning chemical": _d(
        720.0,
        "scenarios: 1.1 kg in a 9 x 24 cm cylinder (1 l of bleach, bottle tapering to a cap)",
        "bleach",
        "bleach bottle",
        "detergent",
        "drain cleaner",
        "chemical bottle",
        "solvent",
    ),
    "laptop": _d(
        1000.0,
        "scenarios: 1.4 kg closed 13-inch laptop, 32 x 22 x 2 cm",
        "notebook computer",
        "computer",
        "macbook",
        "chromebook",
    ),
    # ------------------------------------------------------------ food and kitchen (typical item / enclosing body)
    "cereal box": _d(
        130.0,
        "375 g of corn flakes + 60 g box in 19 x 7 x 28 cm; flakes' bulk density is ~0.12 g/cm^3",
        "food box",
        "cracker box",
        "pasta box",
        "snack box",
    ),
    "bread": _d(
        220.0,
        "an 800 g sandwich loaf in ~3.6 l; bread crumb is 0.2-0.3 g/cm^3",
        "bread loaf",
        "loaf",
        "baguette",
        "bun",
        "bread roll",
        "croissant",
        "cake",
    ),
    "fruit": _d(
        620.0,
        "whole fruit is 0.8-1.0 g/cm^3 (apples float, citrus ~0.95); a round fruit fills 2/3 of its enclosing cylinder",
        "apple",
        "orange",
        "banana",
        "lemon",
        "pear",
        "potato",
        "onion",
        "vegetable",
    ),
    "snack bag": _d(40.0, "150 g of chips in a puffed bag of ~4 l", "chip bag", "bag of chips", "crisps"),
    "egg carton": _d(360.0, "12 eggs (720 g) + 40 g carton in 30 x 10 x 7 cm", "eggs", "egg"),
    "condiment bottle": _d(
        700.0,
        "a 500 ml ketchup bottle (570 g full) in its 0.8 l enclosing cylinder",
        "ketchup bottle",
        "sauce bottle",
        "oil bottle",
        "dish soap",
        "shampoo bottle",
        "spray bottle",
    ),
    "jar": _d(
        1000.0,
        "a full jam jar: 450 g of jam + 190 g of glass in an 8 x 10 cm cylinder is 1280, a spice jar 560",
        "jam jar",
        "spice jar",
    ),
    "glass jar": _d(700.0, "a 0.5 l mason jar, 300 g of glass, part filled, in a 9 x 13 cm cylinder", "mason jar"),
    "plastic container": _d(
        300.0,
        "a lidded food container about a third full of leftovers",
        "food container",
        "tupperware",
        "plastic box",
        "storage box",
        "lunch box",
    ),
    "plastic bowl": _d(60.0, "an empty 50 g plastic bowl in a 15 x 6 cm cylinder", "plastic plate"),
    "plate": _d(
        470.0, "a 500 g ceramic dinner plate, 26 cm across and 2 cm high", "ceramic plate", "dinner plate", "saucer"
    ),
    "cup of coffee": _d(
        850.0,
        "250 ml of coffee + a 300 g mug in a 9 x 10 cm cylinder",
        "coffee",
        "cup of tea",
        "tea",
        "coffee cup",
        "full cup",
        "drink",
    ),
    "teapot": _d(
        600.0,
        "a 700 g ceramic teapot with 0.5 l of tea in ~2 l enclosing spout and handle",
        "coffee pot",
        "french press",
        "carafe",
        "pitcher",
        "jug",
    ),
    "kettle": _d(
        430.0,
        "a 1 kg kettle with 0.5 l of water in ~3.5 l",
        "electric kettle",
        "hot pot",
        "saucepan",
        "pan",
        "frying pan",
        "pot",
    ),
    "knife": _d(550.0, "a 100 g kitchen knife in 30 x 3 x 2 cm", "kitchen knife", "blade", "razor"),
    # ------------------------------------------------------------ soft and light things
    "foam block": _d(30.0, "polyurethane / polystyrene foam is 15-40 kg/m^3", "foam cube", "foam brick"),
    "towel": _d(
        150.0, "a 400 g folded cotton towel in ~2.7 l", "cloth", "rag", "dish towel", "tea towel", "napkin", "washcloth"
    ),
    "plush toy": _d(
        60.0, "200 g of fabric and polyester fill in ~3.5 l", "stuffed animal", "teddy bear", "soft toy", "plushie"
    ),
    "paper bag": _d(100.0, "a bag with some light shopping in it; an empty one is lighter still", "plastic bag", "bag"),
    "pillow": _d(30.0, "a 500 g pillow in 50 x 35 x 15 cm (26 l) is 19, a firmer cushion more", "cushion"),
    "shoe": _d(150.0, "a 350 g sneaker in ~2.3 l", "sneaker", "slipper"),
    "ball": _d(250.0, "a tennis ball, 58 g, in its 6.7 cm enclosing cylinder", "tennis ball", "rubber ball"),
    "tape": _d(
        300.0, "a 120 g roll of duct tape, 10 x 5 cm, its hole included", "tape roll", "duct tape", "masking tape"
    ),
    "eyeglasses": _d(110.0, "30 g in 14 x 5 x 4 cm", "spectacles", "sunglasses", "reading glasses"),
    "light bulb": _d(100.0, "a 30 g bulb in a 6 x 11 cm cylinder", "bulb", "lamp"),
    "headphones": _d(150.0, "250 g over-ear headphones in ~1.7 l", "earbuds", "headset", "earphones"),
    # ------------------------------------------------------------ solid things
    "wooden block": _d(600.0, "pine to beech, 500-700 kg/m^3", "block", "wood block", "toy block", "brick"),
    "toy": _d(200.0, "hollow moulded plastic toys", "plastic toy", "lego", "toy car", "action figure", "rubber duck"),
    "pen": _d(550.0, "6 g in a 1 x 14 cm cylinder", "pencil", "marker", "highlighter", "crayon"),
    "plant pot": _d(
        700.0,
        "a pot of damp soil (1.0-1.3 g/cm^3) tapering inside its enclosing cylinder",
        "potted plant",
        "flower pot",
        "plant",
        "planter",
    ),
    "remote control": _d(
        600.0, "150 g in 20 x 5 x 2.5 cm", "remote", "game controller", "controller", "computer mouse", "mouse"
    ),
    "scissors": _d(330.0, "80 g in 20 x 8 x 1.5 cm", "box cutter", "screwdriver", "tool"),
    "keys": _d(750.0, "60 g of keys in a loose 8 x 5 x 2 cm heap", "key", "wallet"),
    "phone": _d(
        2200.0, "a 190 g smartphone, 15 x 7 x 0.8 cm", "smartphone", "cell phone", "cellphone", "mobile phone", "iphone"
    ),
    "tablet": _d(1600.0, "a 470 g tablet, 25 x 17 x 0.7 cm", "ipad", "e-reader", "kindle"),
    "camera": _d(550.0, "a 500 g camera with lens in ~0.9 l", "digital camera", "webcam", "lens"),
    "picture frame": _d(670.0, "a 400 g 13 x 18 cm frame, 20 x 15 x 2 cm", "photo frame", "mirror"),
    "figurine": _d(
        800.0,
        "porcelain (2.3 g/cm^3) filling about a third of its enclosing body",
        "ceramic figurine",
        "porcelain",
        "statue",
        "ornament",
    ),
    "monitor": _d(150.0, "a 4 kg 24-inch monitor with its stand in ~40 l", "screen", "display", "television", "tv"),
    "power strip": _d(
        670.0, "400 g in 30 x 5 x 4 cm", "extension cord", "charger", "power adapter", "power bank", "battery pack"
    ),
}


def _index(table: dict[str, DensityPrior]) -> dict[tuple[str, ...], str]:
    index: dict[tuple[str, ...], str] = {}
    for name, prior in table.items():
        for phrase in (name, *prior.synonyms):
            index.setdefault(normalize_label(phrase), name)
    return index


_INDEX = _index(DENSITIES)
_LONGEST = max(len(k) for k in _INDEX)


def density_category(label: str) -> str | None:
    """The category a label names (the longest phrase in it, the last one on a tie), or None."""
    words = normalize_label(label)
    best: tuple[int, int] | None = None
    name = None
    for i in range(len(words)):
        for j in range(i + 1, min(len(words), i + _LONGEST) + 1):
            hit = _INDEX.get(words[i:j])
            if hit is not None and (best is None or (j - i, j) > best):
                best, name = (j - i, j), hit
    return name


def density_of(label: str, table: dict[str, float] | None = None, default: float = DEFAULT_DENSITY) -> float:
    """kg/m^3 for ``label``: ``table`` (category -> density; the priors above without one) read
    exactly, else through the category the label names, else ``default``."""
    table = {k: p.density for k, p in DENSITIES.items()} if table is None else table
    if label in table:
        return table[label]
    name = density_category(label)
    return table.get(name, default) if name is not None else default
