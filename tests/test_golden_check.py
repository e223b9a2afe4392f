"""`make golden`'s figure check (benchmarks/golden.py): a figure passes if it shows the same thing,
whatever the bytes; a dropped curve or a changed colour fails; data files are compared exactly.

The figures are drawn like riskrl's (6 x 4.5 in at 150 dpi, constrained layout, lines 1.3 pt, a
legend and labels): two curves with a pale band, over 200 points of fixed sines.
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure

from benchmarks import golden


def draw(path, drop_second=False, second_color="C1", hinting=None, size=(6.0, 4.5)):
    x = np.linspace(0.0, 10.0, 200)
    rc = {"text.hinting": hinting} if hinting else {}
    with matplotlib.rc_context(rc):
        fig = Figure(figsize=size, dpi=150, layout="constrained")
        ax = fig.add_subplot()
        ax.fill_between(x, np.sin(x) - 0.2, np.sin(x) + 0.2, color="C0", alpha=0.25, linewidth=0)
        ax.plot(x, np.sin(x), color="C0", linewidth=1.3, label="first, mean ± 1 sd of 3 seeds")
        if not drop_second:
            ax.plot(x, 0.5 * np.cos(x), color=second_color, linewidth=1.3, label="second")
        ax.set_xlabel("episode")
        ax.set_ylabel("P_fail of the greedy policy")
        ax.set_title("two curves")
        ax.legend(fontsize=8, loc="lower right")
        fig.savefig(path)
    return golden.figure_record(path)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return draw(tmp_path_factory.mktemp("ref") / "fig.png")


def test_the_same_figure_drawn_again_has_the_same_record(reference, tmp_path):
    again = draw(tmp_path / "fig.png")
    assert again == reference
    assert golden.figure_difference(reference, again) is None


def test_other_text_rendering_passes_though_the_bytes_differ(reference, tmp_path):
    """text.hinting none: every glyph antialiased otherwise, as another freetype would."""
    other = draw(tmp_path / "fig.png", hinting="none")
    assert golden.parse_record(other).sha != golden.parse_record(reference).sha
    assert golden.figure_difference(reference, other) is None


def test_pixel_noise_passes(reference, tmp_path):
    """Every pixel of the reference moved by up to 2 levels (seed 0), as antialiasing may."""
    path = tmp_path / "fig.png"
    draw(path)
    rgb = golden.decode_png(path).astype(np.int64)
    noise = np.random.default_rng(0).integers(-2, 3, size=rgb.shape)
    noisy = np.clip(rgb + noise, 0, 255)
    assert golden.figure_difference(reference, golden.image_record(noisy)) is None


def test_the_figure_shifted_by_two_pixels_passes(reference, tmp_path):
    """The whole drawing 2 pixels right and down, as a layout change might place it: lines
    crossing block edges move blocks by 3 levels here (tolerance 6)."""
    path = tmp_path / "fig.png"
    draw(path)
    rgb = golden.decode_png(path)
    shifted = np.full_like(rgb, 255)
    shifted[2:, 2:] = rgb[:-2, :-2]
    moved = golden.parse_record(golden.image_record(shifted))
    assert np.abs(moved.blocks - golden.parse_record(reference).blocks).max() >= 2  # it did move
    assert golden.figure_difference(reference, golden.image_record(shifted)) is None


def test_a_dropped_curve_fails(reference, tmp_path):
    why = golden.figure_difference(reference, draw(tmp_path / "fig.png", drop_second=True))
    assert why is not None and "block" in why


def test_a_changed_line_colour_fails(reference, tmp_path):
    """Orange to red, a near colour on a thin line: too little for the blocks, not for the hues."""
    why = golden.figure_difference(reference, draw(tmp_path / "fig.png", second_color="C3"))
    assert why is not None and why.startswith("hue bin 30 deg") and "-> 0.0000" in why  # orange gone
    why = golden.figure_difference(reference, draw(tmp_path / "fig.png", second_color="C2"))
    assert why is not None


def test_another_size_fails(reference, tmp_path):
    why = golden.figure_difference(reference, draw(tmp_path / "fig.png", size=(6.0, 4.0)))
    assert why == "size 900x675 -> 900x600"


def test_ink_alone_is_checked(reference):
    """Same thumbnail, ink share moved past INK_TOL (e.g. a thin curve spread over all blocks)."""
    head, *rows = reference.splitlines()
    ink = golden.parse_record(reference).ink
    moved = head.replace(f"ink {ink:.5f}", f"ink {ink + 2 * golden.INK_TOL:.5f}")
    assert "ink" in golden.figure_difference(reference, "\n".join([moved, *rows]))


def test_thumbnail_is_the_block_mean():
    rgb = np.zeros((24, 36, 3), dtype=np.uint8)
    rgb[:12, :18] = 255  # top left quarter white
    rgb[12:, 18:, 0] = 100  # bottom right quarter dark red
    t = golden.thumbnail(rgb, grid=2)
    assert t.tolist() == [[[255, 255, 255], [0, 0, 0]], [[0, 0, 0], [100, 0, 0]]]
    # 5 blocks of 36 columns: 8, 7, 7, 7, 7 wide; block 2 (columns 15..21) has 3 white of 7
    assert golden.thumbnail(rgb, grid=5)[0, 2].tolist() == [109, 109, 109]  # 255 x 3 / 7


def test_golden_txt_round_trips_and_data_are_compared_exactly(reference):
    records = {"a/figures/fig.png": reference, "a/risk.csv": "0123456789abcdef"}
    text = golden.format_records(records)
    assert text.splitlines()[0].endswith("  a/figures/fig.png")
    assert len(text.splitlines()) == 2 + golden.GRID + 1  # header, hues, blocks; csv
    assert golden.parse_records(text) == records
    assert golden.differences(records, dict(records)) == {}
    changed = {**records, "a/risk.csv": "0123456789abcdee"}
    assert golden.differences(records, changed) == {"a/risk.csv": "0123456789abcdef -> 0123456789abcdee"}
    assert golden.differences(records, {"a/risk.csv": records["a/risk.csv"]}) == {
        "a/figures/fig.png": "missing"
    }


def test_summary_md_is_hashed_without_the_checkout_it_ran_in(tmp_path):
    a, b = tmp_path / "a.md", tmp_path / "b.md"
    a.write_text("Run directory `/work/x/results/.golden/quick-grid`; 3 seeds\n")
    b.write_text("Run directory `/tmp/clone/results/.golden/quick-grid`; 3 seeds\n")
    assert golden.file_hash(a) == golden.file_hash(b)
    b.write_text("Run directory `/tmp/clone/results/.golden/quick-grid`; 4 seeds\n")
    assert golden.file_hash(a) != golden.file_hash(b)
