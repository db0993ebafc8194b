"""The figures' colours and markers: one colour per controller, law or group name, the same
in every figure (the campaign report and the paper suite), colour-blind safe.

The palette is Okabe and Ito's eight colours (:data:`OKABE_ITO`, distinguishable under the
common colour-vision deficiencies). A name has one colour (:func:`color_of`): the
built-in controllers and laws a fixed one (:data:`NAMED_COLORS`), any other name (a plugin,
a variant, a task) the palette entry its CRC-32 picks, so it too is the same in every
figure unless it meets a name of the same colour: inside one figure (:func:`figure_styles`)
the second takes the next free colour, and beyond eight groups markers and line styles
tell groups of one colour apart, so no two groups of a figure share colour and marker. No
matplotlib here: plain strings.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

#: Okabe & Ito (2008), "Color Universal Design": name -> hex.
OKABE_ITO = {"blue": "#0072B2", "vermillion": "#D55E00", "bluish green": "#009E73",
             "orange": "#E69F00", "reddish purple": "#CC79A7", "sky blue": "#56B4E9",
             "black": "#000000", "yellow": "#F0E442"}
PALETTE = tuple(OKABE_ITO.values())
#: The colours of the built-in controllers and laws (fixed: a study's figures and a
#: campaign's report draw DE-CCM in the same blue).
NAMED_COLORS = {"de-ccm": OKABE_ITO["blue"], "ccm": OKABE_ITO["vermillion"],
                "rccm": OKABE_ITO["reddish purple"], "ad-ccm": OKABE_ITO["orange"],
                "lqr": OKABE_ITO["bluish green"], "min-norm": OKABE_ITO["sky blue"],
                "cancel": OKABE_ITO["black"]}
#: The colours of the flights' verdicts (the report's verdict counts).
STATUS_COLORS = {"ok": OKABE_ITO["bluish green"], "crashed": OKABE_ITO["vermillion"],
                 "flipped": OKABE_ITO["orange"], "diverged": OKABE_ITO["reddish purple"],
                 "controller_failed": OKABE_ITO["sky blue"], "error": OKABE_ITO["black"],
                 "interrupted": OKABE_ITO["yellow"]}
#: Markers, then line styles, for groups of one figure that share a colour.
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINE_STYLES = ("-", "--", ":", "-.")
#: A bar's hatch for each marker (bars of one colour told apart).
HATCHES = {"o": "", "s": "//", "^": "..", "D": "xx", "v": "\\\\", "P": "++", "X": "oo",
           "*": "**"}


@dataclass(frozen=True)
class Style:
    """How a group is drawn: ``color`` (hex), ``marker`` and ``linestyle`` (matplotlib's
    codes)."""

    color: str
    marker: str
    linestyle: str

    def line(self) -> dict:
        """matplotlib line keywords."""
        return {"color": self.color, "marker": self.marker, "linestyle": self.linestyle}

    def as_dict(self) -> dict:
        return {"color": self.color, "marker": self.marker, "linestyle": self.linestyle}


#: The colours a name without a fixed one may get, in probing order: yellow, faint on white,
#: only when the others are taken.
_HASHED = tuple(c for c in PALETTE if c != OKABE_ITO["yellow"])


def color_of(name: str) -> str:
    """The colour of a name: its fixed one (:data:`NAMED_COLORS`), else the palette entry
    (yellow excepted) of its CRC-32."""
    name = str(name)
    if name in NAMED_COLORS:
        return NAMED_COLORS[name]
    return _HASHED[zlib.crc32(name.encode()) % len(_HASHED)]


def figure_styles(names: Iterable[str], color_names: Mapping[str, str] | None = None
                  ) -> dict[str, Style]:
    """{name: Style} of one figure's groups, in the given order. Colour: the names with a
    fixed colour take it first (:data:`NAMED_COLORS`; ``color_names`` maps a group to the
    name whose colour it takes, e.g. a variant to its controller), then every other name
    its own (:func:`color_of`) or, when a group of this figure has it already, the next
    free one of the palette (yellow last); with all eight taken, the least used one, and
    the k-th group of a colour gets the k-th marker and line style. Distinct names never
    share colour and marker (ValueError beyond 8 x 8 names)."""
    names = list(dict.fromkeys(str(n) for n in names))
    key = {n: str((color_names or {}).get(n, n)) for n in names}
    chosen: dict[str, str] = {}
    for n in names:  # the fixed colours first, so a controller keeps its own
        if key[n] in NAMED_COLORS and NAMED_COLORS[key[n]] not in chosen.values():
            chosen[n] = NAMED_COLORS[key[n]]
    probe = (*_HASHED, OKABE_ITO["yellow"])
    for n in names:
        if n in chosen:
            continue
        own = color_of(key[n])
        start = probe.index(own)
        used = list(chosen.values())
        # its own colour when free, else the next free one, else the least used one
        chosen[n] = min(probe[start:] + probe[:start], key=used.count)
    styles: dict[str, Style] = {}
    taken: dict[str, int] = {}
    for n in names:
        color = chosen[n]
        k = taken.get(color, 0)
        if k >= len(MARKERS):
            raise ValueError(f"more than {len(MARKERS)} groups of colour {color} in one "
                             f"figure (at {n!r})")
        taken[color] = k + 1
        styles[n] = Style(color, MARKERS[k], LINE_STYLES[k % len(LINE_STYLES)])
    return styles


__all__ = ["HATCHES", "LINE_STYLES", "MARKERS", "NAMED_COLORS", "OKABE_ITO", "PALETTE",
           "STATUS_COLORS", "Style", "color_of", "figure_styles"]
