-- labtool store on PostgreSQL, schema version 8: the translation of ../008_dem_runs.sql (DEM
-- runs, stored whole and never changed).

CREATE TABLE dem_runs (
    id            text PRIMARY KEY CHECK (length(id) BETWEEN 1 AND 80),
    created_at    text NOT NULL,
    stored_at     text NOT NULL,
    source        text NOT NULL,
    engine        text NOT NULL,
    tool_version  text NOT NULL,
    seed          bigint NOT NULL,
    ranks         bigint NOT NULL CHECK (ranks >= 1),
    grains        bigint NOT NULL CHECK (grains > 0),
    gyrations     bigint NOT NULL CHECK (gyrations >= 1),
    sessions      bigint NOT NULL CHECK (sessions >= 1),
    wall_s        double precision NOT NULL CHECK (wall_s >= 0),
    settings      text NOT NULL CHECK (json_valid(settings)),
    geometry      text NOT NULL CHECK (json_valid(geometry))
);

CREATE TABLE dem_phi (
    run_id      text NOT NULL REFERENCES dem_runs (id),
    gyration    bigint NOT NULL CHECK (gyration >= 0),
    phi         double precision NOT NULL CHECK (phi > 0 AND phi < 1),
    phi_core    double precision CHECK (phi_core IS NULL OR (phi_core > 0 AND phi_core < 1)),
    height_mm   double precision NOT NULL CHECK (height_mm > 0),
    escaped     bigint NOT NULL CHECK (escaped >= 0),
    wall_s      double precision NOT NULL CHECK (wall_s >= 0),
    cpu_s       double precision CHECK (cpu_s IS NULL OR cpu_s >= 0),
    PRIMARY KEY (run_id, gyration)
);

CREATE TRIGGER dem_runs_no_update BEFORE UPDATE ON dem_runs FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'stored DEM runs are not changed; run or import again under a new name');
CREATE TRIGGER dem_phi_no_update BEFORE UPDATE ON dem_phi FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'stored DEM runs are not changed; run or import again under a new name');
CREATE TRIGGER dem_runs_no_delete BEFORE DELETE ON dem_runs FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'stored DEM runs are not deleted');
CREATE TRIGGER dem_phi_no_delete BEFORE DELETE ON dem_phi FOR EACH ROW EXECUTE FUNCTION labtool_refuse(
    'stored DEM runs are not deleted');
