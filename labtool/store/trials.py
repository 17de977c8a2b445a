"""The trial series of a Design ID as stored: its mixes and the Gmm rule of a trial without a
Rice test of its own (docs/design.md). Here, below the design package, because the store's
one Gmm rule (``labtool.store.queries.specimen_gmm``) applies it to every command."""

from __future__ import annotations

import sqlite3

from labtool.errors import InvalidInput, NotFound
from labtool.records import Mix
from labtool.volumetrics import formulas as f


def design_ids(conn: sqlite3.Connection) -> list[str]:
    return [r[0] for r in conn.execute("SELECT DISTINCT design_id FROM mixes WHERE design_id IS NOT NULL ORDER BY design_id")]


def trial_mixes(conn: sqlite3.Connection, design_id: str) -> list[Mix]:
    """The design's trial mixes by increasing Pb; refuses an unknown design or a trial
    without Pb."""
    from labtool.store.queries import load_mix  # queries applies trial_gmm: imported where used

    ids = [r[0] for r in conn.execute("SELECT id FROM mixes WHERE design_id = ? ORDER BY pb_pct, id", (design_id,))]
    if not ids:
        known = ", ".join(design_ids(conn)) or "none (give the mixes a 'Design ID' row in the mix design)"
        raise NotFound(f"design '{design_id}' is not in the store; expected one of: {known}")
    mixes = [load_mix(conn, i) for i in ids]
    no_pb = [m.id for m in mixes if m.pb_pct is None]
    if no_pb:
        raise InvalidInput(f"design {design_id}: trial mix {', '.join(no_pb)} has no Pb; expected each trial's binder content")
    ndes = {m.ndes for m in mixes}
    if len(ndes) > 1:
        raise InvalidInput(f"design {design_id}: the trials have different Ndes ({', '.join(str(n) for n in sorted(ndes, key=str))}); "
                           "expected one design gyration level for the whole series")
    return mixes


def trial_gmm(mix: Mix, trials: list[Mix]) -> tuple[float | None, str]:
    """(Gmm, where it came from) of one trial of a series."""
    if mix.gmm is not None:
        return mix.gmm, "Rice test of this trial"
    if mix.gb is None:
        return None, "no Rice test and no Gb to carry Gse from another trial"
    pb = mix.pb_pct
    assert pb is not None  # trial_mixes refuses a trial without Pb
    if mix.gse is not None:
        return f.gmm_at_binder_content(pb, mix.gse, mix.gb), f"from this trial's Gse {mix.gse:.3f}"
    tested = [(t.pb_pct, t.gmm, t.gb, t.id) for t in trials
              if t.gmm is not None and t.gb is not None and t.pb_pct is not None]
    if not tested:
        return None, "no trial of the series has a Rice test"
    ref_pb, ref_gmm, ref_gb, ref_id = min(tested, key=lambda t: (abs(t[0] - pb), t[0]))
    gse = f.effective_gravity(ref_gmm, ref_pb, ref_gb)
    return (f.gmm_at_binder_content(pb, gse, mix.gb),
            f"Gse {gse:.3f} of trial {ref_id} (Rice at Pb {ref_pb:g} %) carried to Pb {pb:g} %")
