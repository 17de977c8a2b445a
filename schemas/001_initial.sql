-- labtool store, schema version 1.
-- Raw data only: what the lab measured or typed. Derived values (Gmb_est, correction factor,
-- %Gmm, phi_mix) are recomputed from these rows by labtool.volumetrics.density.

CREATE TABLE imports (
    id            INTEGER PRIMARY KEY,
    file_name     TEXT NOT NULL CHECK (length(file_name) > 0),
    sha256        TEXT NOT NULL CHECK (length(sha256) = 64),
    kind          TEXT NOT NULL,            -- e.g. 'sgc_log', 'run_workbook', 'fhwa_workbook'
    imported_at   TEXT NOT NULL,            -- UTC, ISO 8601
    tool_version  TEXT NOT NULL,
    os_user       TEXT NOT NULL,
    command       TEXT NOT NULL,
    row_counts    TEXT NOT NULL CHECK (json_valid(row_counts))
) STRICT;
CREATE INDEX imports_sha256 ON imports (sha256);

CREATE TABLE mixes (
    id                          TEXT PRIMARY KEY CHECK (length(id) > 0),
    import_id                   INTEGER NOT NULL REFERENCES imports (id),
    content_sha256              TEXT NOT NULL,
    nmas_mm                     REAL CHECK (nmas_mm > 0),
    pb_pct                      REAL CHECK (pb_pct > 0 AND pb_pct < 20),
    gb                          REAL CHECK (gb > 0.9 AND gb < 1.2),
    gsb                         REAL CHECK (gsb > 1.5 AND gsb < 3.5),
    gse                         REAL CHECK (gse > 1.5 AND gse < 3.5),
    binder_grade                TEXT,
    binder_viscosity_pa_s       REAL NOT NULL CHECK (binder_viscosity_pa_s > 0),
    binder_viscosity_defaulted  INTEGER NOT NULL CHECK (binder_viscosity_defaulted IN (0, 1)),
    traffic_mesal               REAL CHECK (traffic_mesal >= 0),
    ndes                        INTEGER CHECK (ndes > 0),
    r50_override_mm             REAL CHECK (r50_override_mm > 0),
    notes                       TEXT,
    extra                       TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(extra))
) STRICT;

CREATE TABLE gradations (
    mix_id       TEXT NOT NULL REFERENCES mixes (id) ON DELETE CASCADE,
    sieve_mm     REAL NOT NULL CHECK (sieve_mm > 0),
    pct_passing  REAL NOT NULL CHECK (pct_passing >= 0 AND pct_passing <= 100),
    PRIMARY KEY (mix_id, sieve_mm)
) STRICT, WITHOUT ROWID;

CREATE TABLE specimens (
    id               TEXT PRIMARY KEY CHECK (length(id) > 0),
    mix_id           TEXT NOT NULL REFERENCES mixes (id),
    import_id        INTEGER NOT NULL REFERENCES imports (id),
    content_sha256   TEXT NOT NULL,
    curve_kind       TEXT NOT NULL CHECK (curve_kind IN ('heights', 'pct_gmm')),
    mass_g           REAL CHECK (mass_g > 0),
    diameter_mm      REAL CHECK (diameter_mm > 0),
    pressure_kpa     REAL CHECK (pressure_kpa > 0),
    angle_deg        REAL CHECK (angle_deg > 0),
    compacted_on     TEXT,
    gyration_target  INTEGER CHECK (gyration_target > 0),
    extra_columns    TEXT NOT NULL DEFAULT '[]' CHECK (json_valid(extra_columns)),
    CHECK (curve_kind = 'pct_gmm' OR (mass_g IS NOT NULL AND diameter_mm IS NOT NULL))
) STRICT;
CREATE INDEX specimens_mix ON specimens (mix_id);

-- One row per recorded gyration. height_mm for height logs; pct_gmm_reported for curves that
-- the compactor software already converted (curve-only specimens). Extra log columns as JSON.
CREATE TABLE gyrations (
    specimen_id       TEXT NOT NULL REFERENCES specimens (id) ON DELETE CASCADE,
    n                 INTEGER NOT NULL CHECK (n >= 0),
    height_mm         REAL CHECK (height_mm > 0),
    pct_gmm_reported  REAL CHECK (pct_gmm_reported > 0),
    extra             TEXT CHECK (extra IS NULL OR json_valid(extra)),
    PRIMARY KEY (specimen_id, n),
    CHECK (height_mm IS NOT NULL OR pct_gmm_reported IS NOT NULL)
) STRICT, WITHOUT ROWID;

-- Theoretical maximum specific gravity (Rice test), per mix and sample.
CREATE TABLE gmm_results (
    mix_id                      TEXT NOT NULL REFERENCES mixes (id) ON DELETE CASCADE,
    sample                      TEXT NOT NULL,
    import_id                   INTEGER NOT NULL REFERENCES imports (id),
    method                      TEXT NOT NULL CHECK (method IN ('value', 'bowl', 'flask')),
    gmm                         REAL NOT NULL CHECK (gmm > 1.5 AND gmm < 3.5),
    mass_dry_g                  REAL,   -- A
    mass_in_water_g             REAL,   -- C (bowl method)
    mass_flask_water_g          REAL,   -- D (flask method)
    mass_flask_sample_water_g   REAL,   -- E (flask method)
    PRIMARY KEY (mix_id, sample)
) STRICT, WITHOUT ROWID;

-- Bulk specific gravity of a compacted specimen (SSD method or a reported value).
CREATE TABLE gmb_results (
    specimen_id      TEXT PRIMARY KEY REFERENCES specimens (id) ON DELETE CASCADE,
    import_id        INTEGER NOT NULL REFERENCES imports (id),
    method           TEXT NOT NULL CHECK (method IN ('value', 'ssd')),
    gmb              REAL NOT NULL CHECK (gmb > 1.5 AND gmb < 3.5),
    mass_dry_g       REAL,   -- A
    mass_ssd_g       REAL,   -- B
    mass_in_water_g  REAL,   -- C
    absorption_pct   REAL    -- 100·(B − A)/(B − C), by volume
) STRICT, WITHOUT ROWID;

-- What an import with --replace superseded: the whole old record (with its child rows) as
-- JSON, so nothing a user imported is ever lost.
CREATE TABLE superseded (
    id            INTEGER PRIMARY KEY,
    entity        TEXT NOT NULL CHECK (entity IN ('mix', 'specimen', 'gmm', 'gmb')),
    entity_id     TEXT NOT NULL,
    replaced_by   INTEGER NOT NULL REFERENCES imports (id),
    snapshot      TEXT NOT NULL CHECK (json_valid(snapshot))
) STRICT;
CREATE INDEX superseded_entity ON superseded (entity, entity_id);
