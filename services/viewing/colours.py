"""The colours of velkin's series, one place for the PNG figures and the Rerun view.

Series i (a joint, or a tool axis vx..wz) has one hue. Its actual value is drawn in the full
colour, its reference in a lighter shade of the same hue (and, in the PNGs, dashed and on top), so
that the two are told apart where they coincide and never mistaken for another joint's. A tool
command (NS/controller/tool) is drawn in a darker shade of its axis' hue.
"""

from __future__ import annotations

#: Matplotlib's "tab10" palette: distinct hues that survive a grey-scale print.
PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
LIGHTER = 0.45  # how far a reference's shade goes towards white
DARKER = 0.4  # how far a command's shade goes towards black


def actual_rgb(i: int) -> tuple[int, int, int]:
    """Series i's actual colour, 0..255."""
    return PALETTE[i % len(PALETTE)]


def reference_rgb(i: int) -> tuple[int, int, int]:
    """Series i's reference colour: the actual's hue, lighter."""
    r, g, b = actual_rgb(i)
    return (
        round(r + (255 - r) * LIGHTER),
        round(g + (255 - g) * LIGHTER),
        round(b + (255 - b) * LIGHTER),
    )


def commanded_rgb(i: int) -> tuple[int, int, int]:
    """Series i's command colour: the actual's hue, darker."""
    r, g, b = actual_rgb(i)
    return (round(r * (1 - DARKER)), round(g * (1 - DARKER)), round(b * (1 - DARKER)))


def unit(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    """A 0..255 colour as matplotlib's 0..1."""
    return (rgb[0] / 255, rgb[1] / 255, rgb[2] / 255)
