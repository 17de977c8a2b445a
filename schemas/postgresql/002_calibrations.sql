-- labtool store on PostgreSQL, schema version 2: the translation of ../002_calibrations.sql.
-- The immutability triggers call labtool_refuse with the same message as SQLite's RAISE(ABORT).

CREATE FUNCTION labtool_refuse() RETURNS trigger
LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION '%', TG_ARGV[0] USING ERRCODE = 'restrict_violation';
END;
$$;

CREATE TABLE calibrations (
    version          bigint PRIMARY KEY CHECK (version >= 1),
    created_at       text NOT NULL,
    inputs_sha256    text NOT NULL CHECK (length(inputs_sha256) = 64),
    tool_version     text NOT NULL,
    libraries        text NOT NULL CHECK (json_valid(libraries)),
    command          text NOT NULL,
    settings         text NOT NULL CHECK (json_valid(settings)),
    options          text NOT NULL CHECK (json_valid(options)),
    tau_rp_curve     text NOT NULL CHECK (json_valid(tau_rp_curve)),
    phi0_relation    text NOT NULL CHECK (json_valid(phi0_relation)),
    correlations     text NOT NULL CHECK (json_valid(correlations)),
    diagnostics      text NOT NULL CHECK (json_valid(diagnostics)),
    summary          text NOT NULL CHECK (json_valid(summary))
);
CREATE INDEX calibrations_inputs ON calibrations (inputs_sha256);

CREATE TABLE calibration_parameters (
    version     bigint NOT NULL REFERENCES calibrations (version),
    name        text NOT NULL,
    value       double precision NOT NULL,
    stderr      double precision,
    ci_low      double precision,
    ci_high     double precision,
    unit        text NOT NULL,
    status      text NOT NULL CHECK (status IN ('fitted', 'fixed', 'at_bound')),
    PRIMARY KEY (version, name)
);

CREATE TABLE calibration_specimens (
    version          bigint NOT NULL REFERENCES calibrations (version),
    specimen_id      text NOT NULL,
    mix_id           text NOT NULL,
    import_sha256    text NOT NULL,
    content_sha256   text NOT NULL,
    r50_mm           double precision NOT NULL,
    n_points         bigint NOT NULL CHECK (n_points > 0),
    n_first          bigint NOT NULL,
    n_last           bigint NOT NULL,
    parameters       text NOT NULL CHECK (json_valid(parameters)),
    rmse_pct_gmm     double precision NOT NULL,
    r2               double precision,
    bounds_hit       text NOT NULL CHECK (json_valid(bounds_hit)),
    used_in_curves   bigint NOT NULL CHECK (used_in_curves IN (0, 1)),
    notes            text NOT NULL CHECK (json_valid(notes)),
    PRIMARY KEY (version, specimen_id)
);

CREATE TABLE active_calibration (
    slot          bigint PRIMARY KEY CHECK (slot = 1),
    version       bigint NOT NULL REFERENCES calibrations (version),
    activated_at  text NOT NULL
);

CREATE TRIGGER calibrations_no_update BEFORE UPDATE ON calibrations FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'calibration versions are immutable: calibrations rows cannot be changed; calibrate again for a new version');
CREATE TRIGGER calibrations_no_delete BEFORE DELETE ON calibrations FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'calibration versions are immutable: calibrations rows cannot be deleted; calibrate again for a new version');
CREATE TRIGGER calibration_parameters_no_update BEFORE UPDATE ON calibration_parameters FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'calibration versions are immutable: calibration_parameters rows cannot be changed; calibrate again for a new version');
CREATE TRIGGER calibration_parameters_no_delete BEFORE DELETE ON calibration_parameters FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'calibration versions are immutable: calibration_parameters rows cannot be deleted; calibrate again for a new version');
CREATE TRIGGER calibration_specimens_no_update BEFORE UPDATE ON calibration_specimens FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'calibration versions are immutable: calibration_specimens rows cannot be changed; calibrate again for a new version');
CREATE TRIGGER calibration_specimens_no_delete BEFORE DELETE ON calibration_specimens FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'calibration versions are immutable: calibration_specimens rows cannot be deleted; calibrate again for a new version');
