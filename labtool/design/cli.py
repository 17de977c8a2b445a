"""``labtool design``. Registered on the main group by labtool/cli.py (loaded on first use)."""

from __future__ import annotations

import click

from labtool.output import echo_json


def _f(x, digits=2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


@click.command("design")
@click.argument("design_id")
@click.option("--target-va", type=float, default=4.0, show_default=True, help="Air voids at Ndes to design for, %.")
@click.option("--criteria", default=None, help="Criteria set name or TOML file (default aashto-m323).")
@click.option("--extrapolate", is_flag=True, help="Read the optimum from the fit beyond the trials when they do not bracket the target.")
@click.option("--include-flagged", is_flag=True, help="Average specimens flagged for an incomplete log, no measured Gmb or absorption > 2 % too.")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def design_cmd(obj, design_id, target_va, criteria, extrapolate, include_flagged, as_json):
    """The trial series of DESIGN_ID: per trial Pb the mean Va, VMA, VFA, %Gmm at Nini and
    Nmax, DP and Gmb at Ndes; the optimum Pb where Va = --target-va; the properties and
    criteria checks there; with a calibration, the model's predicted series.

    \b
    Example:
      labtool design 3N50D
      labtool design 3N50D --target-va 3.5 --json
    """
    r = obj.store.design(design_id, target_va=target_va, criteria=criteria, extrapolate=extrapolate,
                         include_flagged=include_flagged).to_json_dict()
    if as_json:
        echo_json(r)
        return
    lv = r["levels"] or {}
    click.echo(f"design {design_id}: {len(r['trials'])} trials; criteria {r['criteria']['name']} "
               f"(Nini {lv.get('nini')}, Ndes {lv.get('ndes')}, Nmax {lv.get('nmax')}); Gmm: {r['gmm_method']}")
    click.echo(f"{'trial':<14} {'Pb %':>5} {'n':>2} {'Va %':>6} {'VMA %':>6} {'VFA %':>6} {'%Gmm Nini':>9} "
               f"{'%Gmm Nmax':>9} {'DP':>5} {'Gmb':>6}")
    rows = r["trials"] + [dict(r["at_optimum"], mix="optimum", n_specimens=None)]
    for t in rows:
        n = "" if t.get("n_specimens") is None else t["n_specimens"]
        click.echo(f"{t['mix']:<14} {_f(t['pb_pct']):>5} {n:>2} {_f(t['va']):>6} {_f(t['vma']):>6} {_f(t['vfa'], 1):>6} "
                   f"{_f(t['pct_gmm_nini']):>9} {_f(t['pct_gmm_nmax']):>9} {_f(t['dp']):>5} {_f(t['gmb'], 3):>6}")
    fit = r["fits"]["va"]
    click.echo(f"optimum Pb {r['optimum_pb']:.2f} % at Va {r['target_va']:g} % ({fit['kind']} fit of Va on Pb"
               f"{', extrapolated' if r['extrapolated'] else ''})")
    click.echo("checks at the optimum:")
    for c in r["checks"]:
        verdict = {True: "pass", False: "FAIL", None: "n/a"}[c["pass"]]
        click.echo(f"  {c['name']:<16} {_f(c['value']):>8}  {c['limit']:<24} {verdict}")
    p = r["predicted"]
    if p and p["available"]:
        opt = "-" if p["optimum_pb"] is None else f"{p['optimum_pb']:.2f} %"
        click.echo(f"model (calibration {p['calibration_version']}): predicted optimum Pb {opt}")
        for a in p["from_one_trial"]:
            err = "-" if a["optimum_error"] is None else f"{a['optimum_error']:+.2f}"
            click.echo(f"  from {a['compacted']} alone: {a['trials_saved']} trials ({a['specimens_saved']} specimens) "
                       f"not compacted; Va error RMSE {a['va_rmse']:.2f} %, max {a['va_max_abs_error']:.2f} %; "
                       f"optimum {_f(a['optimum_pb'])} % ({err})")
    elif p:
        click.echo(f"model: no predicted series ({p['reason']})")
    for t in r["trials"]:
        for x in t["left_out"]:
            click.echo(f"note: {t['mix']}: specimen {x['id']} not averaged ({x['reason']})", err=True)
    for note in r["notes"]:
        click.echo(f"note: {note}", err=True)
