"""Words of an object label, as the label table and the density priors both read them: lowercase,
anything but letters and digits a space, trailing instance numbers dropped ("mug_01" -> "mug"),
plurals made singular. One reading, so a label finds its risk level and its density alike.
"""

from __future__ import annotations

import re

_IRREGULAR = {
    "potatoes": "potato",
    "tomatoes": "tomato",
    "mice": "mouse",
    "knives": "knife",
    "loaves": "loaf",
    "leaves": "leaf",
    "shelves": "shelf",
    "people": "person",
    "children": "child",
    "lens": "lens",
    "lenses": "lens",
    "dice": "die",
    "teeth": "tooth",
    "feet": "foot",
    "series": "series",
    "species": "species",
}


def singular(word: str) -> str:
    """A crude but symmetric singular: table phrases and labels go through the same rules."""
    if word in _IRREGULAR:
        return _IRREGULAR[word]
    if len(word) <= 3:
        return word
    if word.endswith("ies") and len(word) > 4:
        return word[:-3] + "y"
    if word.endswith(("sses", "shes", "ches", "xes", "zes")):
        return word[:-2]
    if word.endswith("s") and not word.endswith(("ss", "us", "is")):
        return word[:-1]
    return word


def normalize_label(label: str) -> tuple[str, ...]:
    """Words of a label, lowercase and singular, without instance numbers."""
    words = re.sub(r"[^0-9a-z]+", " ", label.lower()).split()
    out = []
    for w in words:
        w = re.sub(r"\d+$", "", w)
        if w:
            out.append(singular(w))
    return tuple(out)
