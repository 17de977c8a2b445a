"""Target and tolerance limits of each production quantity, from a criteria set.

A criteria set (``labtool/criteria/*.toml``, docs/volumetrics.md) may carry
``[[tolerance]]`` rows, one per quantity::

    [[tolerance]]
    quantity = "gmm"          # one of QC_QUANTITIES
    target = "jmf"            # a number, or "jmf": the mix's job-mix formula value
    minus = 0.020             # lower limit = target - minus
    plus = 0.020              # upper limit = target + plus
    # min = 3.0 / max = 5.0   absolute limits instead (a number, or "criteria": the set's
    #                         design limit for this mix: %Gmm at Nini max, minimum VMA)
    confirmed = false         # false: not checked against the agency's current text
    note = "..."

Production samples (``labtool.qc.samples``) add the corrected binder content
(``quantity = "binder_content"``, AASHTO T 308) and % passing a sieve (``quantity =
"passing"`` with ``sieve_mm = 4.75``); their JMF is the mix design's Pb and gradation.

A quantity without a row gets its limits from the set's design criteria where it has one:
%Gmm at Ndes = ``[pct_gmm] ndes_target ± ndes_tolerance`` (Va = 100 − that), %Gmm at Nini
at most the traffic row's limit, VMA at least the NMAS's minimum. Gmb and Gmm have no
design criterion and are charted without tolerance limits unless a row gives them.

The JMF values (``target = "jmf"``): a set may name them per mix in a ``[jmf."MIX"]``
table (``gmm = 2.512``, ``gmb = 2.411``, ``vma = 15.1``, ...). Otherwise they come from the
mix design: Gmm = the mean of the mix's Rice results that belong to no specimen (not a
log's, nor a named production sample's), %Gmm at Ndes = the design target, Va = 100 − that,
Gmb = Gmm × target %Gmm / 100, VMA from that Gmb with the mix's Gsb and Pb.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from labtool.volumetrics import formulas as f

QC_QUANTITIES = (
    ("va", "Va, air voids at Ndes", "%", 2),
    ("pct_gmm_nini", "%Gmm at Nini", "%", 2),
    ("pct_gmm_ndes", "%Gmm at Ndes", "%", 2),
    ("gmb", "Gmb, measured", "", 3),
    ("gmm", "Gmm, Rice", "", 3),
    ("vma", "VMA at Ndes", "%", 2),
)
"""(key, label, unit, decimals) of the charted quantities, in print order."""
QC_KEYS = tuple(q[0] for q in QC_QUANTITIES)
BINDER_KEY = "binder_content"
"""The corrected binder content of a production sample, % by mass of mix (AASHTO T 308)."""


def passing_key(sieve_mm: float) -> str:
    """The key of % passing a sieve: ``passing_4.75`` (mm)."""
    return f"passing_{sieve_mm:g}"


def sample_quantities(sieves_mm) -> tuple[tuple[str, str, str, int], ...]:
    """(key, label, unit, decimals) of the production-sample quantities: the corrected binder
    content, then % passing each sieve of ``sieves_mm`` (coarsest first)."""
    return ((BINDER_KEY, "Binder content (T 308)", "%", 2),
            *((passing_key(s), f"Passing {s:g} mm", "%", 1) for s in sorted(sieves_mm, reverse=True)))


class ToleranceError(ValueError):
    """A [[tolerance]] row that cannot be used; the message names the set and the row."""


@dataclass(frozen=True)
class Limits:
    target: float | None
    low: float | None
    high: float | None
    source: str
    confirmed: bool = True
    note: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def jmf_values(crit, mix, design_gmm: float | None, keys=QC_KEYS) -> dict[str, tuple[float, str]]:
    """(value, where it came from) of each JMF value known for the mix (of ``keys``)."""
    out: dict[str, tuple[float, str]] = {}
    if mix.pb_pct is not None:
        out[BINDER_KEY] = (float(mix.pb_pct), "the mix design's Pb")
    if mix.gradation is not None:
        for size, pct in zip(mix.gradation.sieve_mm, mix.gradation.pct_passing):
            out[passing_key(size)] = (float(pct), "the mix design's gradation")
    ndes_target = crit.data.get("pct_gmm", {}).get("ndes_target")
    if design_gmm is not None:
        out["gmm"] = (design_gmm, "mean of the mix's Rice results of no specimen, the design's")
    if ndes_target is not None:
        out["pct_gmm_ndes"] = (float(ndes_target), f"{crit.name} design target")
        out["va"] = (100.0 - float(ndes_target), f"{crit.name} design target")
        if design_gmm is not None:
            gmb = f.gmb_from_pct_gmm(design_gmm, float(ndes_target))
            out["gmb"] = (gmb, f"design Gmm × {float(ndes_target):g} %Gmm / 100")
            if mix.gsb is not None and mix.pb_pct is not None:
                out["vma"] = (f.vma_pct(gmb, mix.gsb, mix.pb_pct), "from the design Gmb, the mix's Gsb and Pb")
    for key, value in crit.data.get("jmf", {}).get(mix.id, {}).items():
        if key in keys:
            out[key] = (float(value), f"JMF of mix {mix.id} in {crit.name}")
    return out


def row_key(crit, i: int, row: dict) -> str:
    """The quantity key of the set's ``[[tolerance]]`` row ``i``: its ``quantity``, or for
    ``quantity = "passing"`` the sieve's key (``passing_4.75``).

    Raises
    ------
    ToleranceError
        An unknown quantity, or a passing row without a sieve size in mm.
    """
    key = row.get("quantity")
    if key == "passing":
        size = row.get("sieve_mm")
        if isinstance(size, bool) or not isinstance(size, (int, float)) or not size > 0:
            raise ToleranceError(f"{crit.path}: [[tolerance]] row {i + 1}: passing needs sieve_mm, the sieve "
                                 f"opening in mm (e.g. 4.75); got {size!r}")
        return passing_key(float(size))
    if key not in QC_KEYS + (BINDER_KEY,):
        raise ToleranceError(f"{crit.path}: [[tolerance]] row {i + 1}: quantity {key!r} is not one of "
                             f"{', '.join(QC_KEYS + (BINDER_KEY, 'passing'))}")
    return key


def tolerance_sieves(crit) -> list[float]:
    """The sieves (mm) the set's ``[[tolerance]]`` rows give limits for."""
    return [float(r["sieve_mm"]) for r in crit.data.get("tolerance", [])
            if r.get("quantity") == "passing" and isinstance(r.get("sieve_mm"), (int, float))]


def _design_limits(crit, key: str, levels, nmas_mm) -> Limits | None:
    pct = crit.data.get("pct_gmm", {})
    target, tol = pct.get("ndes_target"), pct.get("ndes_tolerance")
    name = f"{crit.name} design criteria"
    if key == "pct_gmm_ndes" and target is not None and tol is not None:
        return Limits(float(target), float(target) - float(tol), float(target) + float(tol),
                      f"{name}: {float(target):g} ± {float(tol):g} %Gmm at Ndes")
    if key == "va" and target is not None and tol is not None:
        va = 100.0 - float(target)
        return Limits(va, va - float(tol), va + float(tol), f"{name}: Va {va:g} ± {float(tol):g} %")
    if key == "pct_gmm_nini" and levels is not None and levels.pct_gmm_nini_max is not None:
        return Limits(None, None, float(levels.pct_gmm_nini_max),
                      f"{name}: %Gmm at Nini ≤ {levels.pct_gmm_nini_max:g}")
    if key == "vma" and nmas_mm is not None and (vma := crit.vma_min_pct(nmas_mm)) is not None:
        return Limits(None, vma, None, f"{name}: VMA ≥ {vma:g} % for NMAS {nmas_mm:g} mm")
    return None


def _criteria_limit(crit, key: str, bound: str, levels, nmas_mm) -> float | None:
    design = _design_limits(crit, key, levels, nmas_mm)
    if design is None:
        return None
    return design.low if bound == "min" else design.high


def quantity_limits(crit, mix, levels, nmas_mm, design_gmm: float | None,
                    extra_keys: tuple[str, ...] = ()) -> dict[str, Limits | None]:
    """Limits of every quantity in QC_QUANTITIES and ``extra_keys`` (production-sample
    quantities) for this mix (None: no limits known), with a sentence saying where they
    come from."""
    rows = {}
    for i, row in enumerate(crit.data.get("tolerance", [])):
        rows[row_key(crit, i, row)] = (i, row)
    keys = QC_KEYS + tuple(extra_keys)
    jmf = jmf_values(crit, mix, design_gmm, keys)
    out: dict[str, Limits | None] = {}
    for key in keys:
        if key not in rows:
            out[key] = _design_limits(crit, key, levels, nmas_mm)
            continue
        i, row = rows[key]
        where = f"{crit.path}: [[tolerance]] row {i + 1} ({key})"
        target, source = row.get("target"), f"{crit.name} tolerance"
        missing = None
        if target == "jmf":
            if key in jmf:
                target, how = jmf[key]
                source += f" around the JMF {key} ({how})"
            else:
                target, missing = None, f"no JMF {key} for mix {mix.id}"
        elif target is not None and not isinstance(target, (int, float)):
            raise ToleranceError(f"{where}: target {target!r}; expected a number or \"jmf\"")
        low = high = None
        for bound in ("min", "max"):
            value = row.get(bound)
            if value == "criteria":
                value = _criteria_limit(crit, key, bound, levels, nmas_mm)
            elif value is not None and not isinstance(value, (int, float)):
                raise ToleranceError(f"{where}: {bound} {value!r}; expected a number or \"criteria\"")
            if bound == "min":
                low = None if value is None else float(value)
            else:
                high = None if value is None else float(value)
        if target is not None:
            if "minus" in row:
                low = float(target) - float(row["minus"])
            if "plus" in row:
                high = float(target) + float(row["plus"])
        if missing and low is None and high is None:
            source += f": not available ({missing})"
        out[key] = Limits(None if target is None else float(target), low, high, source,
                          bool(row.get("confirmed", True)), row.get("note"))
    return out
