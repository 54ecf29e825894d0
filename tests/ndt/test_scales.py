"""Fixed display scales: one documented range per quantity, user-settable."""

from __future__ import annotations

import pytest

from backend.ndt import SCALES, NdtError, scale_for


def test_fixed_scales_and_user_ranges() -> None:
    assert scale_for("amplitude").range_si == (0.0, 100.0)
    th = scale_for("cscan_thickness")
    assert (th.display_unit, th.factor, th.range_si) == ("mm", 1e3, (0.0, 0.015))
    assert scale_for("friction").unit == "1" and "dimensionless" in scale_for("friction").title
    assert scale_for("thickness", vmin=2.0, vmax=8.0).range_si == pytest.approx((0.002, 0.008))
    assert set(SCALES) >= {"amplitude", "backwall", "thickness", "tof", "offset", "friction"}
    with pytest.raises(NdtError, match="must be > vmin"):
        scale_for("tof", vmin=5.0, vmax=1.0)
    with pytest.raises(NdtError, match="no display scale for map 'colour'"):
        scale_for("colour")
