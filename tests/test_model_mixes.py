"""Test mixes for the model tests: the paper's Table 1 gradations with PG64-22 at 0.25 Pa·s."""

from labtool.records import Gradation, Mix

TABLE1_SIEVES_MM = (12.5, 9.5, 6.3, 4.75, 2.36, 1.18, 0.60, 0.30, 0.15, 0.075)
TABLE1_PASSING = {
    "3N30": (100, 94.1, 71.5, 60.5, 42.4, 29.2, 19.7, 11.5, 6.1, 4.6),
    "3N50": (100, 94.7, 72.2, 61.3, 38.2, 24.9, 16.4, 9.9, 5.7, 4.3),
    "3N100": (100, 95.3, 72.9, 62.0, 34.0, 20.4, 12.8, 7.6, 4.2, 3.0),
}
TABLE1_R50_MM = {"3N30": 1.41, "3N50": 1.54, "3N100": 1.68}
TABLE1_TAU_RP = {"3N30": 27.6, "3N50": 26.3, "3N100": 24.4}


def table1_mix(name: str, override_r50: bool = False, **kw) -> Mix:
    """A Table 1 mix; Pb 5 %, Gsb 2.65, Gb 1.03 (the paper gives none of them)."""
    base = dict(
        id=name, gradation=Gradation(TABLE1_SIEVES_MM, TABLE1_PASSING[name]), pb_pct=5.0,
        gsb=2.65, gb=1.03, binder_grade="PG64-22", binder_viscosity_pa_s=0.25,
        binder_viscosity_defaulted=False,
        r50_override_mm=TABLE1_R50_MM[name] if override_r50 else None)
    base.update(kw)
    return Mix(**base)


def test_table1_gradations_are_closed_and_decreasing():
    for passing in TABLE1_PASSING.values():
        assert passing[0] == 100
        assert all(a >= b for a, b in zip(passing, passing[1:]))
