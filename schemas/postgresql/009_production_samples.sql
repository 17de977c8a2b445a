-- labtool store on PostgreSQL, schema version 9: the translation of
-- ../009_production_samples.sql (production samples and their sieves; Lot and Sublot of a Gmb
-- row; 'sample' among the entities superseded keeps). PostgreSQL changes superseded's CHECK
-- in place, where SQLite rebuilds the table: the same table, rows and triggers result.

CREATE TABLE production_samples (
    mix_id                  text NOT NULL REFERENCES mixes (id),
    sample                  text NOT NULL CHECK (length(sample) > 0),
    import_id               bigint NOT NULL REFERENCES imports (id),
    content_sha256          text NOT NULL,
    sampled_on              text CHECK (sampled_on IS NULL OR length(sampled_on) = 10),
    lot                     text,
    sublot                  text,
    binder_measured_pct     double precision CHECK (binder_measured_pct IS NULL OR (binder_measured_pct > 0 AND binder_measured_pct < 20)),
    calibration_factor_pct  double precision CHECK (calibration_factor_pct IS NULL OR abs(calibration_factor_pct) < 5),
    CHECK ((binder_measured_pct IS NULL) = (calibration_factor_pct IS NULL)),
    PRIMARY KEY (mix_id, sample)
);
CREATE INDEX production_samples_date ON production_samples (mix_id, sampled_on);

CREATE TABLE production_sieves (
    mix_id       text NOT NULL,
    sample       text NOT NULL,
    sieve_mm     double precision NOT NULL CHECK (sieve_mm > 0),
    pct_passing  double precision NOT NULL CHECK (pct_passing >= 0 AND pct_passing <= 100),
    PRIMARY KEY (mix_id, sample, sieve_mm),
    FOREIGN KEY (mix_id, sample) REFERENCES production_samples (mix_id, sample) ON DELETE CASCADE
);

ALTER TABLE gmb_results ADD COLUMN lot text;
ALTER TABLE gmb_results ADD COLUMN sublot text;

ALTER TABLE superseded DROP CONSTRAINT superseded_entity_check;
ALTER TABLE superseded ADD CONSTRAINT superseded_entity_check CHECK (entity IN ('mix', 'specimen', 'gmm', 'gmb', 'sample'));

CREATE TRIGGER production_samples_delete_recorded AFTER DELETE ON production_samples FOR EACH ROW
EXECUTE FUNCTION labtool_delete_recorded();
