"""Formulas as pictures: LaTeX rendered by matplotlib's mathtext into self-contained SVG or PNG.

The report (one self-contained HTML file) and the documentation site show the errata's printed and
corrected formulas as mathematics without needing a network or a TeX installation at view time.
mathtext understands a large subset of TeX math (fractions, roots, sub/superscripts, accents,
Greek, ``\\left( \\right)``); a formula it cannot parse is drawn as its plain source text instead,
so rendering never fails.
"""

from __future__ import annotations

import functools
import io
import re

import matplotlib

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402

# TeX commands mathtext does not know, mapped to ones it does (or dropped).
_SUBSTITUTIONS = (
    (r"\underline{M}", r"\underline{M}"),
    (r"\operatorname", r"\mathrm"),
    (r"\boldsymbol", r"\mathbf"),
    (r"\bm", r"\mathbf"),
    (r"\mathbb{1}", r"\mathbf{1}"),
    (r"\intercal", r"\top"),
    (r"\,", r"\ "),
    (r"\!", ""),
    (r"\displaystyle", ""),
)


def mathtext_source(latex: str) -> str:
    """``latex`` adapted to mathtext: alignment marks and unknown commands removed, wrapped in $...$."""
    s = latex.strip().strip("$")
    s = s.replace("&", "").replace("\\\\", " ")
    for a, b in _SUBSTITUTIONS:
        s = s.replace(a, b)
    s = re.sub(r"\\(?:begin|end)\{[a-z*]+\}", "", s)
    s = re.sub(r"\\underline\{([^{}]*)\}", r"\\underline{\1}", s)
    return f"${s}$"


_PAD_PT = 0.03 * 72        # the margin bbox_inches="tight", pad_inches=0.03 leaves


def _render_svg_once(text: str, fontsize: float, dpi: int) -> bytes:
    """SVG of the mathtext ``text`` with the formula parsed once.

    mathtext's parse (pyparsing) is nearly all the cost of a picture and is cached per parser,
    and every renderer brings its own parser: ``savefig(bbox_inches="tight")`` draws twice with
    two renderers and parses each line two or three times.  Here one shared parser measures the
    formula and the one renderer that draws it uses the same parser (its layout and its glyph
    paths both hit the parse cached by the measurement), so each line is parsed once."""
    from matplotlib.backends.backend_svg import RendererSVG
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import text_to_path

    prop = FontProperties(size=fontsize)
    w, h, descent = text_to_path.get_text_width_height_descent(text, prop, ismath=True)
    W, H = w + 2 * _PAD_PT, h + 2 * _PAD_PT
    fig = Figure(figsize=(W / 72.0, H / 72.0), dpi=72)
    fig.patch.set_visible(False)                        # transparent, as transparent=True
    fig.text(_PAD_PT / W, (_PAD_PT + descent) / H, text, fontproperties=prop)
    buf = io.StringIO()
    renderer = RendererSVG(W, H, buf, image_dpi=dpi)
    renderer._text2path = text_to_path                  # the parser that measured it
    fig.draw(renderer)
    renderer.finalize()
    return buf.getvalue().encode("utf-8")


def _render(text: str, fmt: str, fontsize: float, dpi: int, math: bool) -> bytes:
    if math and fmt == "svg":
        try:
            return _render_svg_once(text, fontsize, dpi)
        except (ValueError, RuntimeError):
            raise
        except Exception:       # a matplotlib without these internals: the general path below
            pass
    fig = Figure(figsize=(0.01, 0.01))
    FigureCanvasAgg(fig)
    fig.text(0, 0, text, fontsize=fontsize, family="monospace" if not math else None)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi, bbox_inches="tight", pad_inches=0.03, transparent=True)
    return buf.getvalue()


@functools.lru_cache(maxsize=512)
def render_formula(latex: str, fmt: str = "svg", *, fontsize: float = 12.0, dpi: int = 150) -> tuple[bytes, bool]:
    """(image bytes, True) of ``latex`` rendered as mathematics, or (image of the source text, False)
    when mathtext cannot parse it.  ``fmt`` is "svg" or "png".  Remembered per process: the errata
    repeat lines (a printed and a corrected form share most of their terms)."""
    src = mathtext_source(latex)
    try:
        return _render(src, fmt, fontsize, dpi, True), True
    except (ValueError, RuntimeError):
        text = latex.strip()
        return _render(text.replace("$", r"\$"), fmt, fontsize * 0.8, dpi, False), False


def split_terms(latex: str, width: int = 140) -> list[str]:
    """``latex`` cut at top-level ``+`` / ``-`` signs into lines of about ``width`` characters, so a
    long expansion (the chapter's (27) or (30) run to thousands of characters) reads as a stack of
    lines instead of one unreadably wide picture.  Cuts happen only outside braces and outside
    ``\\left ... \\right`` pairs; the sign starts the next line."""
    s = latex.strip().strip("$")
    cuts, depth, i = [], 0, 0
    while i < len(s):
        if s.startswith("\\left", i):
            depth += 1
            i += 5
            continue
        if s.startswith("\\right", i):
            depth -= 1
            i += 6
            continue
        ch = s[i]
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        elif ch in "+-" and depth == 0 and i > 0 and s[i - 1] == " ":
            cuts.append(i)
        i += 1
    lines, start, last = [], 0, 0
    for c in cuts + [len(s)]:
        if c - start > width and last > start:
            lines.append(s[start:last].strip())
            start = last
        last = c
    lines.append(s[start:].strip())
    return [ln for ln in lines if ln]


def render_formula_lines(latex: str, fmt: str = "svg", *, width: int = 140, fontsize: float = 12.0) -> list[tuple[bytes, bool]]:
    """:func:`render_formula` of each line of :func:`split_terms`."""
    return [render_formula(ln, fmt, fontsize=fontsize) for ln in split_terms(latex, width)]
