"""Volumetrics and compaction indices of a specimen or a mix, as JSON-ready dicts.

This is what the CLI (``labtool volumetrics``) and the report call. Every quantity that
cannot be computed is ``None`` and ``not_available[key]`` names the missing input; a
missing value is never 0.

Where Gmb comes from: a specimen's corrected curve gives %Gmm at Ndes, so
Gmb(Ndes) = Gmm·%Gmm(Ndes)/100 with the Gmm the curve was computed with. Va and VMA use
that Gmb. For a specimen compacted to exactly Ndes with a measured Gmb, this is the measured
Gmb (the correction factor makes the last curve point agree with it).
"""

from __future__ import annotations

import math
import statistics

from labtool.records import Mix, SpecimenCurve
from labtool.volumetrics import formulas as f
from labtool.volumetrics import indices as ix
from labtool.volumetrics.criteria import CriteriaSet, Levels, check_values, load_criteria

LEVELS_PCT = {"n89": 89.0, "n92": 92.0, "n96": 96.0, "n98": 98.0}

SPECIMEN_QUANTITIES = ("pct_gmm_nini", "pct_gmm_ndes", "pct_gmm_nmax", "gmb_ndes", "va",
                       "vma", "vfa", "n89", "n92", "n96", "n98", "k", "c1", "cdi", "tdi",
                       "locking_point")
"""Per-specimen numbers that a mix result averages (with range and sd)."""


LISTED_IDS = 10
"""A message names at most this many specimens, then says how many more."""


def list_ids(ids: list[str], limit: int = LISTED_IDS) -> str:
    """'a, b, c' or, for a long list, 'a, b, …, j and 1,990 more' (a production mix has
    thousands of specimens; a warning must stay one line)."""
    ids = list(ids)
    if len(ids) <= limit:
        return ", ".join(ids)
    return f"{', '.join(ids[:limit])} and {len(ids) - limit:,} more"


def _criteria(criteria) -> CriteriaSet:
    return criteria if isinstance(criteria, CriteriaSet) else load_criteria(criteria)


def _lacking(**inputs) -> str | None:
    """'not available: mix has no Gsb, Pb' for the inputs that are None, else None."""
    names = [name for name, value in inputs.items() if value is None]
    return f"not available: mix has no {', '.join(names)}" if names else None


def _needs(what: str, reason: str) -> str:
    """'not available: needs VMA (mix has no Gsb)' from the reason the input is missing."""
    return f"not available: needs {what} ({reason.removeprefix('not available: ')})"


def mix_properties(mix: Mix) -> tuple[dict, dict, list[str]]:
    """Gse, Pba, Pbe, P0.075, DP and NMAS of a mix: (values, not_available, notes)."""
    values: dict = {}
    na: dict = {}
    notes: list[str] = []

    if mix.gse is not None:
        values["gse"], values["gse_source"] = mix.gse, "mix"
    elif (why := _lacking(Gmm=mix.gmm, Pb=mix.pb_pct, Gb=mix.gb)) is None:
        assert mix.gmm is not None and mix.pb_pct is not None and mix.gb is not None  # none lacking
        values["gse"] = f.effective_gravity(mix.gmm, mix.pb_pct, mix.gb)
        values["gse_source"] = "computed from Gmm, Pb and Gb"
    else:
        values["gse"], values["gse_source"], na["gse"] = None, None, why

    if (why := _lacking(Gse=values["gse"], Gsb=mix.gsb, Gb=mix.gb)) is None:
        assert mix.gsb is not None and mix.gb is not None  # none lacking
        values["pba"] = f.absorbed_binder_pct(values["gse"], mix.gsb, mix.gb)
    else:
        values["pba"], na["pba"] = None, why
    if values["pba"] is None:
        values["pbe"], na["pbe"] = None, _needs("Pba", na["pba"])
    elif mix.pb_pct is None:
        values["pbe"], na["pbe"] = None, "not available: mix has no Pb"
    else:
        values["pbe"] = f.effective_binder_pct(mix.pb_pct, values["pba"])

    p0075 = f.passing_at(mix.gradation, 0.075) if mix.gradation is not None else None
    values["p0075"] = p0075
    if p0075 is None:
        na["p0075"] = ("not available: mix has no gradation" if mix.gradation is None
                       else "not available: gradation has no 0.075 mm sieve")
        values["dp"], na["dp"] = None, na["p0075"]
    elif values["pbe"] is None:
        values["dp"], na["dp"] = None, _needs("Pbe", na["pbe"])
    else:
        values["dp"] = f.dust_proportion(p0075, values["pbe"])

    from_gradation = f.nmas_mm(mix.gradation) if mix.gradation is not None else None
    if mix.nmas_mm is not None:
        values["nmas_mm"], values["nmas_source"] = mix.nmas_mm, "mix"
        if from_gradation is not None and abs(from_gradation - mix.nmas_mm) > 1e-6:
            notes.append(f"mix states NMAS {mix.nmas_mm:g} mm; its gradation gives "
                         f"{from_gradation:g} mm by the 10 % retained rule; the mix value is used")
    elif from_gradation is not None:
        values["nmas_mm"], values["nmas_source"] = from_gradation, "gradation (10 % retained rule)"
    else:
        values["nmas_mm"], values["nmas_source"] = None, None
        na["nmas_mm"] = ("not available: mix has no NMAS and no gradation" if mix.gradation is None
                         else "not available: NMAS cannot be read from the gradation")
    return values, na, notes


def _levels_dict(levels: Levels | None) -> dict:
    if levels is None:
        return {"nini": None, "ndes": None, "nmax": None, "levels_source": None,
                "traffic_mesal": None, "traffic_source": None}
    return {"nini": levels.nini, "ndes": levels.ndes, "nmax": levels.nmax,
            "levels_source": levels.source, "traffic_mesal": levels.traffic_mesal,
            "traffic_source": levels.traffic_source}


def _settings(cdi_baseline, tdi_baseline, tdi_extrapolate, locking_rule,
              locking_resolution_mm, fit_from_n, fit_to_n) -> dict:
    return {"cdi_baseline": cdi_baseline, "tdi_baseline": tdi_baseline,
            "tdi_extrapolate": tdi_extrapolate, "locking_rule": locking_rule,
            "locking_resolution_mm": locking_resolution_mm, "fit_from_n": fit_from_n,
            "fit_to_n": fit_to_n}


def _no_pct(g) -> str | None:
    """Why a curve has no %Gmm quantities (NaN at every gyration: no Gmm), else None."""
    return None if any(math.isfinite(x) for x in g) else "not available: no %Gmm (specimen and mix have no Gmm)"


def _gmb_at_ndes_from_heights(curve: SpecimenCurve, levels: Levels | None) -> float | None:
    """Gmb at Ndes of a height log with a measured Gmb, without Gmm: C·Gmb_est(Ndes) =
    Gmb measured·h_final/h_Ndes; None when the log has no heights, no Gmb or no Ndes reading."""
    if levels is None or curve.gmb_est is None or curve.correction is None:
        return None
    at = ix.pct_gmm_at(curve.gyration, curve.gmb_est, levels.ndes)
    return None if at is None else curve.correction * at


def level_volumetrics(curve: SpecimenCurve, mix: Mix, levels: Levels | None) -> tuple[dict, dict, list[str]]:
    """%Gmm at Nini, Ndes and Nmax, and Va, Gmb, VMA and VFA at Ndes of one specimen at
    ``levels``: (values, not_available, notes). The part of ``specimen_volumetrics`` that
    production control charts read for each of thousands of specimens."""
    n, g = curve.gyration, curve.pct_gmm
    out: dict = {}
    na: dict = {}
    notes: list[str] = []
    first, last = float(n[0]), float(n[-1])
    # A curve without %Gmm (no Gmm for the specimen or its mix) has NaN at every gyration:
    # every %Gmm quantity is then not available, never a NaN that a check would fail.
    no_pct = _no_pct(g)
    for key, attr in (("pct_gmm_nini", "nini"), ("pct_gmm_ndes", "ndes"), ("pct_gmm_nmax", "nmax")):
        if no_pct:
            out[key], na[key] = None, no_pct
            continue
        if levels is None:
            out[key] = None
            na[key] = "not available: mix has no Ndes or traffic level (give --ndes)"
            continue
        at = getattr(levels, attr)
        out[key] = ix.pct_gmm_at(n, g, at)
        if out[key] is None:
            side = f"ends at N = {last:g}, before" if at > last else f"starts at N = {first:g}, after"
            na[key] = f"not available: curve {side} {attr.capitalize()} = {at}"

    gmm = curve.gmm if curve.gmm is not None else mix.gmm
    if curve.gmm is not None and mix.gmm is not None and abs(curve.gmm - mix.gmm) > 1e-9:
        notes.append(f"specimen Gmm {curve.gmm:g} differs from mix Gmm {mix.gmm:g}; "
                     "the specimen's (the one its %Gmm used) is used")
    pct_ndes = out["pct_gmm_ndes"]
    gmb_heights = _gmb_at_ndes_from_heights(curve, levels) if no_pct else None
    if gmb_heights is not None and no_pct is not None:  # heights are read only without %Gmm
        # no Gmm, but Gmb at Ndes from the heights (C·Gmb_est, AASHTO T 312) gives VMA; Va and VFA need Gmm
        out["gmb_ndes"] = gmb_heights
        out["va"] = out["vfa"] = None
        na["va"] = no_pct
        why = _lacking(Gsb=mix.gsb, Pb=mix.pb_pct)
        out["vma"] = (f.vma_pct(gmb_heights, mix.gsb, mix.pb_pct)
                      if mix.gsb is not None and mix.pb_pct is not None else None)
        if why is not None:
            na["vma"] = why
        na["vfa"] = _needs("Va", no_pct)
    elif pct_ndes is None:
        out["gmb_ndes"] = out["va"] = out["vma"] = out["vfa"] = None
        for key in ("gmb_ndes", "va", "vma", "vfa"):
            na[key] = _needs("%Gmm at Ndes", na["pct_gmm_ndes"])
    else:
        # Va = 100·(Gmm - Gmb)/Gmm with Gmb = Gmm·%Gmm/100 reduces to 100 - %Gmm: no Gmm needed.
        out["va"] = 100.0 - pct_ndes
        out["gmb_ndes"] = f.gmb_from_pct_gmm(gmm, pct_ndes) if gmm is not None else None
        if gmm is None:
            na["gmb_ndes"] = "not available: specimen and mix have no Gmm"
        why = _lacking(Gmm=gmm, Gsb=mix.gsb, Pb=mix.pb_pct)
        if why is None:
            assert mix.gsb is not None and mix.pb_pct is not None  # none lacking
            out["vma"] = f.vma_pct(out["gmb_ndes"], mix.gsb, mix.pb_pct)
            out["vfa"] = f.vfa_pct(out["vma"], out["va"])
        else:
            out["vma"] = out["vfa"] = None
            na["vma"] = why
            na["vfa"] = _needs("VMA", why)
        if (curve.gmb is not None and out["gmb_ndes"] is not None and levels is not None and last == levels.ndes
                and abs(curve.gmb - out["gmb_ndes"]) > 0.001):
            notes.append(f"measured Gmb {curve.gmb:.3f} and Gmm·%Gmm(Ndes)/100 = "
                         f"{out['gmb_ndes']:.3f} disagree although the log ends at Ndes")
    return out, na, notes


def specimen_volumetrics(curve: SpecimenCurve, mix: Mix, criteria: CriteriaSet | str | None = None,
                         ndes: int | None = None, *, cdi_baseline: str | float = "start",
                         tdi_baseline: str | float = "start", tdi_extrapolate: bool = True,
                         locking_rule: str = ix.LOCKING_RULE,
                         locking_resolution_mm: float = ix.LOCKING_RESOLUTION_MM,
                         fit_from_n: float = 1, fit_to_n: float | None = None) -> dict:
    """Volumetrics, compaction indices and criteria checks of one specimen.

    ``ndes`` overrides the mix's design level; Nini and Nmax follow from the criteria set.
    ``fit_to_n=None`` fits the log-linear line over N = ``fit_from_n``..Ndes (..last
    record when Ndes is not known). See docs/volumetrics.md for every key.
    """
    crit = _criteria(criteria)
    n, g = curve.gyration, curve.pct_gmm
    values, na, notes = mix_properties(mix)
    levels = crit.levels(mix.traffic_mesal, mix.ndes, ndes)
    if levels is not None:
        notes.extend(levels.notes)
    out: dict = {"specimen_id": curve.id, "mix_id": curve.mix_id, "criteria": crit.describe()}
    out.update(_levels_dict(levels))

    level_values, level_na, level_notes = level_volumetrics(curve, mix, levels)
    out.update(level_values)
    na.update(level_na)
    notes.extend(level_notes)
    no_pct = _no_pct(g)
    out["gmb_source"] = "Gmm·%Gmm(Ndes)/100 from the corrected curve"
    out["gmb_measured"] = curve.gmb
    out.update(values)

    for key, level in LEVELS_PCT.items():
        out[key] = None if no_pct else ix.n_at_pct_gmm(n, g, level)
        if out[key] is None:
            na[key] = no_pct or f"not available: curve never reaches {level:g} %Gmm"

    fit_to = fit_to_n if fit_to_n is not None else (levels.ndes if levels else None)
    fit = None if no_pct else ix.log_linear_fit(n, g, fit_from_n, fit_to)
    out["k"] = fit.k if fit else None
    out["c1"] = fit.c1 if fit else None
    out["fit"] = fit.to_dict() if fit else None
    if fit is None and no_pct:
        na["k"] = na["c1"] = no_pct
    elif fit is None:
        na["k"] = na["c1"] = f"not available: fewer than two records with N >= 1 in N = {fit_from_n:g}..{fit_to}"
    elif fit_to is not None and fit.n_to < fit_to:
        notes.append(f"log-linear fit asked for N up to {fit_to:g}; the log ends at {fit.n_to:g}")
    elif fit_to is None:
        notes.append("Ndes not known: log-linear fit over all records with N >= 1")

    if no_pct:
        reason = no_pct.removeprefix("not available: ")
        c = ix.DensificationIndex(None, str(cdi_baseline), None, None, note=reason)
        t = ix.DensificationIndex(None, str(tdi_baseline), None, None, note=reason)
    else:
        c = ix.cdi(n, g, baseline=cdi_baseline)
        t = ix.tdi(n, g, baseline=tdi_baseline, extrapolate=tdi_extrapolate)
    out["cdi"], out["cdi_detail"] = c.value, c.to_dict()
    out["tdi"], out["tdi_detail"] = t.value, t.to_dict()
    out["tdi_extrapolated"] = t.extrapolated
    for key, idx in (("cdi", c), ("tdi", t)):
        if idx.value is None:
            na[key] = f"not available: {idx.note}"

    if curve.height_mm is None:
        out["locking_point"] = None
        out["locking_detail"] = {"n": None, "rule": locking_rule,
                                 "resolution_mm": locking_resolution_mm, "reading": None}
        na["locking_point"] = "not available: curve has no heights"
    else:
        lp = ix.locking_point(n, curve.height_mm, locking_rule, locking_resolution_mm)
        out["locking_point"], out["locking_detail"] = lp.n, lp.to_dict()
        if lp.n is None:
            na["locking_point"] = f"not available: no {locking_rule} run of equal heights in the log"

    out["gradation_class"] = crit.gradation_class(values["nmas_mm"], mix.gradation)
    out["checks"] = check_values(out, crit, levels, values["nmas_mm"], na)
    out["settings"] = _settings(cdi_baseline, tdi_baseline, tdi_extrapolate, locking_rule,
                                locking_resolution_mm, fit_from_n, fit_to_n)
    out["not_available"] = na
    out["notes"] = notes
    return out


def _spread(values: list[float]) -> dict:
    return {"n": len(values), "min": min(values), "max": max(values),
            "range": max(values) - min(values),
            "sd": statistics.stdev(values) if len(values) > 1 else None}


def mix_volumetrics(mix: Mix, curves: list[SpecimenCurve], criteria: CriteriaSet | str | None = None,
                    ndes: int | None = None, **options) -> dict:
    """Per-specimen results, their mean and replicate spread, and checks on the mean.

    The top-level quantity keys are the means over the specimens (``None`` unless every
    specimen has the value, so a mean never hides a specimen that did not reach a level;
    the exception is ``pct_gmm_nmax``, the mean of the specimens whose log reaches Nmax);
    ``spread[key]`` gives n, min, max, range and sd (sample sd, None for one specimen) over
    the specimens that have it. ``options`` go to ``specimen_volumetrics``.
    """
    crit = _criteria(criteria)
    wrong = [c.id for c in curves if c.mix_id != mix.id]
    if wrong:
        raise ValueError(f"specimens {', '.join(wrong)} do not belong to mix {mix.id}")
    return combine_specimens(mix, [specimen_volumetrics(c, mix, crit, ndes, **options) for c in curves], crit, ndes)


def combine_specimens(mix: Mix, specimens: list[dict], criteria: CriteriaSet | str | None = None,
                      ndes: int | None = None) -> dict:
    """The mix result of ``mix_volumetrics`` from per-specimen results already computed
    (``specimen_volumetrics`` dicts; only the quantity keys, ``specimen_id``,
    ``not_available``, ``tdi_extrapolated`` and ``settings`` are read), so that a caller
    streaming thousands of curves keeps only their numbers."""
    crit = _criteria(criteria)
    values, na, notes = mix_properties(mix)
    levels = crit.levels(mix.traffic_mesal, mix.ndes, ndes)
    if levels is not None:
        notes.extend(levels.notes)
    out: dict = {"mix_id": mix.id, "criteria": crit.describe(), "n_specimens": len(specimens),
                 "specimen_ids": [s["specimen_id"] for s in specimens]}
    out.update(_levels_dict(levels))
    out.update(values)
    spread: dict = {}
    for key in SPECIMEN_QUANTITIES:
        have = [s[key] for s in specimens if s[key] is not None]
        spread[key] = _spread(have) if have else None
        if specimens and len(have) == len(specimens):
            out[key] = statistics.fmean(have)
            continue
        if key == "pct_gmm_nmax" and have:
            # %Gmm at Nmax is verified on the specimens compacted to Nmax, usually not all
            out[key] = statistics.fmean(have)
            ids = [s["specimen_id"] for s in specimens if s[key] is not None]
            notes.append(f"pct_gmm_nmax: mean of the {len(have)} of {len(specimens)} specimens "
                         f"whose log reaches Nmax ({list_ids(ids)})")
            continue
        out[key] = None
        if not specimens:
            na[key] = "not available: mix has no specimens"
        else:
            missing = [s for s in specimens if s[key] is None]
            reasons = sorted({s["not_available"].get(key, "not available")
                              .removeprefix("not available: ") for s in missing})
            if len(missing) == len(specimens) and len(reasons) == 1:
                na[key] = f"not available: {reasons[0]}"
            else:
                na[key] = (f"not available for {len(missing)} of {len(specimens)} specimens "
                           f"({list_ids([s['specimen_id'] for s in missing])}): "
                           f"{'; '.join(reasons)}")
    out["tdi_extrapolated"] = any(s["tdi_extrapolated"] for s in specimens)
    out["gmb_source"] = "mean over specimens of Gmm·%Gmm(Ndes)/100 from the corrected curves"
    out["spread"] = spread
    out["gradation_class"] = crit.gradation_class(values["nmas_mm"], mix.gradation)
    out["checks"] = check_values(out, crit, levels, values["nmas_mm"], na)
    out["settings"] = specimens[0]["settings"] if specimens else None
    out["specimens"] = specimens
    out["not_available"] = na
    out["notes"] = notes
    return out
