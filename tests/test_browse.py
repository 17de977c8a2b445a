"""labtool browse: the store in Datasette, read-only, with metadata and canned queries
(driven through Datasette's own test client)."""

from __future__ import annotations

import asyncio
import json
import sqlite3

import pytest

import labtool
from conftest import SAMPLE
from labtool.store.browse import CANNED_QUERIES, TABLES, column_doc, datasette_app, metadata, store_columns

pytest.importorskip("datasette")


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A store of the paper-3N sample data (file labtool.db) and a Datasette over it."""
    path = tmp_path_factory.mktemp("browse") / "labtool.db"
    with labtool.open(path, create=True) as store:
        store.import_files([SAMPLE / "paper-3N"])
        columns = store_columns(store.conn)
        expected = {"curve": store.curves(specimen="3N50-1"), "specimens": store.specimens(mix="3N50"),
                    "volumetrics": store.volumetrics("3N50")}
    ds = datasette_app(path, columns, allow_sql=True)  # the read-only guard holds for a visitor's own SQL too
    asyncio.run(ds.invoke_startup())
    return path, ds, columns, expected


def get(ds, url):
    return asyncio.run(ds.client.get(url))


def test_every_table_view_and_column_has_a_title_unit_and_description(served):
    _, _, columns, _ = served
    assert {"curves", "specimen_summary", "mix_gmm", "mixes", "specimens", "gyrations", "audit_log"} <= set(columns)
    undocumented = [f"{t}.{c}" for t, cols in columns.items() for c in cols if column_doc(t, c) is None]
    assert undocumented == []
    assert [t for t in columns if t not in TABLES] == []
    for t, cols in columns.items():
        for c in cols:
            title, unit, text = column_doc(t, c)
            assert title and text, f"{t}.{c}"
    assert column_doc("curves", "height_mm")[1] == "mm" and column_doc("curves", "pct_gmm")[1] == "% of Gmm"
    meta = metadata("labtool", columns)["databases"]["labtool"]
    assert meta["tables"]["curves"]["columns"]["pct_gmm"].startswith("%Gmm(N) [% of Gmm]: ")


def test_the_curves_view_serves_what_labtool_computes(served):
    _, ds, _, expected = served
    r = get(ds, "/labtool/curves.json?specimen_id=3N50-1&_shape=array&_size=max")
    assert r.status_code == 200
    rows = r.json()
    frame = expected["curve"]
    assert [row["gyration"] for row in rows] == list(frame["gyration"])
    assert [row["pct_gmm"] for row in rows] == pytest.approx(list(frame["pct_gmm"]), rel=1e-12)
    assert [row["height_mm"] for row in rows] == list(frame["height_mm"])
    page = get(ds, "/labtool/curves?specimen_id=3N50-1")
    assert page.status_code == 200
    html = page.text
    assert "Compaction curves" in html and "Corrected density 100·C·Gmb_est(N)/Gmm (AASHTO T 312)" in html
    assert "95.3098280631" in get(ds, "/labtool/curves?specimen_id=3N50-1&gyration=100").text


def test_canned_queries_specimens_of_a_mix_pct_gmm_at_ndes_and_the_audit_trail(served):
    _, ds, _, expected = served
    assert set(CANNED_QUERIES) == {"specimens_of_mix", "pct_gmm_at_ndes", "curve_of_specimen", "audit_trail"}
    rows = get(ds, "/labtool/specimens_of_mix.json?mix=3N50&_shape=array").json()
    assert [r["specimen_id"] for r in rows] == ["3N50-1", "3N50-2", "3N50-3", "3N50-4"]
    at_ndes = get(ds, "/labtool/pct_gmm_at_ndes.json?mix=3N50&_shape=array").json()
    api = expected["specimens"].set_index("id")["pct_gmm_ndes"]
    assert {r["specimen_id"]: r["pct_gmm_ndes"] for r in at_ndes} == pytest.approx(api.to_dict(), rel=1e-12)
    # every 3N50 log has a row at Ndes = 100, so the mean is the mix's %Gmm at Ndes (volumetrics)
    assert at_ndes[0]["mix_mean_pct_gmm_ndes"] == pytest.approx(expected["volumetrics"]["pct_gmm_ndes"], abs=5e-4)
    assert at_ndes[0]["va_pct"] == pytest.approx(100 - api["3N50-1"], abs=0.005)
    every_mix = get(ds, "/labtool/pct_gmm_at_ndes.json?mix=&_shape=array").json()
    assert {r["mix_id"] for r in every_mix} == {"3N30", "3N50", "3N100"}
    trail = get(ds, "/labtool/audit_trail.json?target=3N50-1&_shape=array").json()
    assert trail and {r["entity_id"] for r in trail} == {"3N50-1"} and trail[0]["action"] == "import"
    curve = get(ds, "/labtool/curve_of_specimen.json?specimen=3N50-1&_shape=array").json()
    assert len(curve) == len(expected["curve"])


def test_the_store_cannot_be_changed_through_the_browser(served):
    path, ds, _, _ = served
    before = sqlite3.connect(path).execute("SELECT count(*) FROM mixes").fetchone()[0]
    r = get(ds, "/labtool.json?sql=" + "DELETE FROM mixes")
    assert r.status_code == 400 and "SELECT" in json.dumps(r.json())
    r = get(ds, "/labtool.json?sql=" + "SELECT 1; DROP VIEW curves")
    assert r.status_code == 400
    assert sqlite3.connect(path).execute("SELECT count(*) FROM mixes").fetchone()[0] == before == 3
    assert get(ds, "/labtool.db").status_code in (403, 404)  # no download of the file


def test_browse_refuses_a_missing_store(tmp_path):
    from click.testing import CliRunner

    from labtool.cli import cli

    r = CliRunner().invoke(cli, ["--db", str(tmp_path / "nope.db"), "browse"])
    assert r.exit_code == 1 and "no labtool store here" in r.stderr and not (tmp_path / "nope.db").exists()
