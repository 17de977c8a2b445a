"""``labtool qc``: a production mix's control charts as text or JSON. Registered on the main
group by labtool/cli.py; a thin layer over ``labtool.qc.qc_charts``."""

from __future__ import annotations

import datetime as dt

import click

from labtool.output import echo_json

SHOWN_FLAGS = 20
"""Flags listed per quantity in the text output (--json has all)."""


def _day(value: str | None, option: str) -> str | None:
    if value is None:
        return None
    try:
        return dt.date.fromisoformat(value).isoformat()
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a date; expected YYYY-MM-DD", param_hint=option) from None


def _num(x, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


@click.command("qc")
@click.argument("mix_id")
@click.option("--from", "date_from", default=None, help="First compaction date, YYYY-MM-DD (inclusive).")
@click.option("--to", "date_to", default=None, help="Last compaction date, YYYY-MM-DD (inclusive).")
@click.option("--criteria", default=None,
              help="Criteria set with the tolerances (name or TOML file; default aashto-m323's design criteria).")
@click.option("--ndes", type=click.IntRange(1, 1000), default=None, help="Design gyrations instead of the mix's.")
@click.option("--by", "by", type=click.Choice(["lot"]), default=None,
              help="Also summarise per lot: percent within limits (AASHTO R 9) and pay factor per quantity.")
@click.option("--json", "as_json", is_flag=True, help="Per quantity: points, limits and flags; per lot: PWL and pay.")
@click.pass_obj
def qc_cmd(obj, mix_id, date_from, date_to, criteria, ndes, by, as_json):
    """Control charts of a production mix: Va, %Gmm at Nini and Ndes, Gmb, Gmm and VMA per
    specimen over compaction date (and, from imported production samples, the binder
    content corrected by the ignition oven's calibration factor and % passing the control
    sieves per sample), against the JMF target and tolerance limits, with the
    individuals / moving-range control limits and the run rules (beyond limits, runs on one
    side of the centre line, trends) flagged with the specimens involved.

    \b
    Example:
      labtool qc PLANT-12.5 --from 2026-05-01 --criteria dot-production
      labtool qc PLANT-12.5 --json > qc.json
      labtool qc PLANT-12.5 --by lot --criteria dot-production
    """
    from labtool.qc import qc_charts

    date_from, date_to = _day(date_from, "--from"), _day(date_to, "--to")
    if date_from and date_to and date_from > date_to:
        raise click.BadParameter(f"--from {date_from} is after --to {date_to}", param_hint="--from")
    result = qc_charts(obj.conn, mix_id, criteria, date_from, date_to, ndes)
    if as_json:
        echo_json(result)
        return
    span = f"{result['first_date']} to {result['last_date']}" if result["n_specimens"] else "no dated specimens"
    click.echo(f"mix {result['mix']}: {result['n_specimens']} specimens, {span}; criteria {result['criteria']['name']} "
               f"(Nini {result['nini']}, Ndes {result['ndes']})")
    counts: dict = {}
    for sp in result["specimens"]:
        counts[sp["gmm_source"] or "none"] = counts.get(sp["gmm_source"] or "none", 0) + 1
    if result["samples"]:
        click.echo(f"{len(result['samples'])} production samples: binder content corrected by the oven's calibration "
                   "factor (AASHTO T 308), % passing the control sieves")
    if counts:
        click.echo(f"Gmm per specimen ({result['gmm_rule']['window_days']}-day window): "
                   + ", ".join(f"{n} {kind}" for kind, n in counts.items()))
    if result["undated"]:
        click.echo(f"warning: {len(result['undated'])} specimens have no ISO 8601 compaction date and are not charted",
                   err=True)
    if result["left_out"]:
        click.echo(f"not charted ({len(result['left_out'])}, left out of the mix's means): "
                   + "; ".join(f"{x['id']} ({x['reason']})" for x in result["left_out"]))
    click.echo(f"{'quantity':<22} {'n':>5} {'mean':>8} {'sd':>7} {'min':>8} {'max':>8} {'target':>8} "
               f"{'tolerance':>17} {'out':>4} {'flags':>5}")
    for q in result["quantities"]:
        c, lim, d = q["control"], q["limits"] or {}, q["digits"]
        tol = f"{_num(lim.get('low'), d)}..{_num(lim.get('high'), d)}" if lim else "none"
        click.echo(f"{q['label']:<22} {c['n']:>5} {_num(c['centre'], d):>8} {_num(c['sd'], d + 1):>7} "
                   f"{_num(c['min'], d):>8} {_num(c['max'], d):>8} {_num(lim.get('target'), d):>8} {tol:>17} "
                   f"{q['out_of_tolerance']:>4} {len(q['flags']):>5}")
    for q in result["quantities"]:
        for fl in q["flags"][:SHOWN_FLAGS]:
            who = fl["specimens"][0] if len(fl["specimens"]) == 1 else f"{fl['specimens'][0]} .. {fl['specimens'][-1]}"
            click.echo(f"  {q['key']}: {fl['rule']}: {who} ({fl['dates'][0]}"
                       f"{'' if fl['dates'][0] == fl['dates'][1] else ' to ' + str(fl['dates'][1])}): {fl['text']}")
        if len(q["flags"]) > SHOWN_FLAGS:
            click.echo(f"  {q['key']}: {len(q['flags']) - SHOWN_FLAGS} more flags (see --json)")
    if by == "lot":
        _lots(result)
    unconfirmed = [q["key"] for q in result["quantities"] if q["limits"] and not q["limits"]["confirmed"]]
    if unconfirmed:
        click.echo(f"note: the {result['criteria']['name']} limits of {', '.join(unconfirmed)} are not confirmed "
                   "against the agency's current text", err=True)


def _lots(result: dict) -> None:
    """Per lot: its dates and sublots, then per quantity n, mean, sd, Q_L, Q_U, PWL and pay factor."""
    digits = {q["key"]: q["digits"] for q in result["quantities"]}
    if not result["lots"]:
        click.echo("no lots: no specimen's log has a 'Lot' row, no production sample a Lot (docs/qc.md)")
        return
    for lot in result["lots"]:
        click.echo(f"lot {lot['lot']}: {lot['first_date']} to {lot['last_date']}, {len(lot['sublots'])} sublots, "
                   f"{lot['n_specimens']} specimens" + (f", {lot['n_samples']} samples" if lot["n_samples"] else ""))
        click.echo(f"  {'quantity':<14} {'n':>3} {'mean':>8} {'sd':>7} {'LSL':>7} {'USL':>7} {'Q_L':>6} {'Q_U':>6} "
                   f"{'PWL %':>6} {'pay':>5}")
        for q in lot["quantities"]:
            d = digits[q["key"]]
            click.echo(f"  {q['key']:<14} {q['n']:>3} {_num(q['mean'], d):>8} {_num(q['sd'], d + 1):>7} "
                       f"{_num(q['lsl'], d):>7} {_num(q['usl'], d):>7} {_num(q['q_lower'], 2):>6} "
                       f"{_num(q['q_upper'], 2):>6} {_num(q['pwl'], 1):>6} {_num(q['pay_factor'], 2):>5}")
    if result["pay"]["table"] and not result["pay"]["confirmed"]:
        click.echo(f"note: the {result['criteria']['name']} pay factors are not confirmed against the agency's "
                   "current text", err=True)
