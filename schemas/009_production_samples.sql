-- labtool store, schema version 9: production samples (docs/qc.md, "Binder content and
-- gradation"): per sample of a production mix, the ignition-oven result (AASHTO T 308) as
-- measured with the oven's calibration factor, and the gradation of the recovered aggregate
-- (% passing per sieve). Raw values only: the corrected binder content (measured − factor)
-- is computed whenever it is shown, never stored.

CREATE TABLE production_samples (
    mix_id                  TEXT NOT NULL REFERENCES mixes (id),
    sample                  TEXT NOT NULL CHECK (length(sample) > 0),
    import_id               INTEGER NOT NULL REFERENCES imports (id),
    content_sha256          TEXT NOT NULL,
    sampled_on              TEXT CHECK (sampled_on IS NULL OR length(sampled_on) = 10),   -- YYYY-MM-DD
    lot                     TEXT,
    sublot                  TEXT,
    binder_measured_pct     REAL CHECK (binder_measured_pct IS NULL OR (binder_measured_pct > 0 AND binder_measured_pct < 20)),
    calibration_factor_pct  REAL CHECK (calibration_factor_pct IS NULL OR abs(calibration_factor_pct) < 5),
    CHECK ((binder_measured_pct IS NULL) = (calibration_factor_pct IS NULL)),
    PRIMARY KEY (mix_id, sample)
) STRICT, WITHOUT ROWID;
CREATE INDEX production_samples_date ON production_samples (mix_id, sampled_on);

CREATE TABLE production_sieves (
    mix_id       TEXT NOT NULL,
    sample       TEXT NOT NULL,
    sieve_mm     REAL NOT NULL CHECK (sieve_mm > 0),
    pct_passing  REAL NOT NULL CHECK (pct_passing >= 0 AND pct_passing <= 100),
    PRIMARY KEY (mix_id, sample, sieve_mm),
    FOREIGN KEY (mix_id, sample) REFERENCES production_samples (mix_id, sample) ON DELETE CASCADE
) STRICT, WITHOUT ROWID;

-- A bench sheet's Gmb row may name the specimen's lot and sublot, as its log's Lot and Sublot
-- rows do (NULL: not given; the log's, when it names them, must agree).
ALTER TABLE gmb_results ADD COLUMN lot TEXT;
ALTER TABLE gmb_results ADD COLUMN sublot TEXT;

-- superseded keeps a replaced production sample too: the table is rebuilt with 'sample'
-- among its entities (SQLite cannot change a CHECK in place); its rows are copied unchanged.
CREATE TABLE superseded_new (
    id            INTEGER PRIMARY KEY,
    entity        TEXT NOT NULL CHECK (entity IN ('mix', 'specimen', 'gmm', 'gmb', 'sample')),
    entity_id     TEXT NOT NULL,
    replaced_by   INTEGER NOT NULL REFERENCES imports (id),
    snapshot      TEXT NOT NULL CHECK (json_valid(snapshot))
) STRICT;
INSERT INTO superseded_new (id, entity, entity_id, replaced_by, snapshot)
SELECT id, entity, entity_id, replaced_by, snapshot FROM superseded ORDER BY id;
DROP TABLE superseded;
ALTER TABLE superseded_new RENAME TO superseded;
CREATE INDEX superseded_entity ON superseded (entity, entity_id);

CREATE TRIGGER superseded_no_update BEFORE UPDATE ON superseded
BEGIN
    SELECT RAISE(ABORT, 'superseded is append-only: a superseded record stays as it was');
END;

CREATE TRIGGER superseded_no_delete BEFORE DELETE ON superseded
BEGIN
    SELECT RAISE(ABORT, 'superseded is append-only: a superseded record stays retrievable');
END;

CREATE TRIGGER production_samples_delete_recorded AFTER DELETE ON production_samples
WHEN coalesce((SELECT action FROM audit_log WHERE entity = 'sample' AND entity_id = OLD.mix_id || ' / ' || OLD.sample
               ORDER BY id DESC LIMIT 1), '') <> 'delete'
BEGIN
    INSERT INTO audit_log (at, os_user, command, tool_version, action, entity, entity_id, mix_id, import_id, replaced, details)
    VALUES (strftime('%Y-%m-%dT%H:%M:%S+00:00', 'now'), 'unknown', 'DELETE outside labtool', '-', 'delete', 'sample',
            OLD.mix_id || ' / ' || OLD.sample, OLD.mix_id, OLD.import_id,
            json_object('row', json_object('mix_id', OLD.mix_id, 'sample', OLD.sample, 'import_id', OLD.import_id,
                        'sampled_on', OLD.sampled_on, 'lot', OLD.lot, 'sublot', OLD.sublot,
                        'binder_measured_pct', OLD.binder_measured_pct,
                        'calibration_factor_pct', OLD.calibration_factor_pct)),
            json_object('recorded_by', 'trigger production_samples_delete_recorded'));
END;
