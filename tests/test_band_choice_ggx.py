"""The bake's default band choice on the metal-ball acceptance stage against the GGX roughness × bands table.

docs/tradeoffs.md ("The GGX lobe: roughness × bands", ``benchmarks/ggx_bands.py``)
measured TPFL with the GGX lobe against ``prtusd reference`` on
:mod:`prtusd.testing.metalball`; the smallest B within 1.25× of each
roughness's best is 7, 7, 6, 6 at roughness 0.2, 0.4, 0.7, 1.0 (:data:`TABLE_PICKS`).
The rule (:func:`prtusd.bake.choices.choose_bands` with the GGX weights of
:func:`prtusd.bake.choices.band_weights`, the default target, ``--max-bands 8``)
must pick the table's B, or one fewer where its bound shows the one band in between
carrying nothing: the ball's transfer is the clamped cosine nearly everywhere,
whose odd bands ≥ 3 vanish, and band 5 of its floor-lit texels is under the
noise margin at 256 rays, so the bound at B = 5 and B = 6 is the same. The
table's own 5-vs-6 difference there (0.57 % vs 0.47 %, 0.52 % vs 0.29 %) is
under the reference's noise (2.75 %, 3.48 %): the doc's "the 1.25× rule is
weak for rough lobes".

48² texels, 256 rays, one bake per roughness (the transfer is the same; the
weights are not): about 4 s.
"""

from __future__ import annotations

import pytest

from prtusd.bake import choices, decisions, pipeline
from prtusd.bake import settings as bake
from prtusd.testing import metalball

#: The smallest B within 1.25× of the best per roughness, docs/tradeoffs.md.
TABLE_PICKS = {0.2: 7, 0.4: 7, 0.7: 6, 1.0: 6}


def test_default_rule_picks_the_tables_bands_on_the_metal_ball(tmp_path, monkeypatch):
    seen = {}
    choose = choices.choose_bands

    def recording(coeffs, noise, weights, **kw):
        c = choose(coeffs, noise, weights, **kw)
        seen[len(coeffs)] = c
        return c

    monkeypatch.setattr(decisions.choices, "choose_bands", recording)
    picks = {}
    for r, want in TABLE_PICKS.items():
        stage = metalball.metal_ball(tmp_path / f"ball-{r}.usda", r)
        seen.clear()
        result = pipeline.bake_stage(str(stage), str(tmp_path / f"baked-{r}.usda"),
                                     bake.BakeSettings(resolution=48, max_bands=8, jobs=2))
        ball = result.decisions["/World/Sphere"]["bands"]
        picks[r] = ball["value"]
        assert ball["target"] == bake.BakeSettings().band_error and ball["max"] == 8
        choice = next(c for c in seen.values() if c.bands == picks[r] and c.reason == ball["reason"])
        if picks[r] != want:
            assert picks[r] == want - 1, (r, picks, TABLE_PICKS)
            # one fewer only where the band in between carries nothing the bound can see
            assert choice.errors[want - 1] == pytest.approx(choice.errors[want], rel=1e-12, abs=0.0), choice.errors
    assert picks[0.2] == TABLE_PICKS[0.2] and picks[0.4] == TABLE_PICKS[0.4], picks
