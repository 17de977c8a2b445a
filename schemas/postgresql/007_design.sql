-- labtool store on PostgreSQL, schema version 7: the translation of ../007_design.sql (trial
-- series, compaction record, specimen status).

ALTER TABLE mixes ADD COLUMN design_id text CHECK (design_id IS NULL OR length(design_id) > 0);
CREATE INDEX mixes_design ON mixes (design_id);

ALTER TABLE specimens ADD COLUMN compaction_temp_c double precision CHECK (compaction_temp_c IS NULL OR (compaction_temp_c > 50 AND compaction_temp_c < 250));
ALTER TABLE specimens ADD COLUMN compactor_id text CHECK (compactor_id IS NULL OR length(compactor_id) > 0);
ALTER TABLE specimens ADD COLUMN operator text CHECK (operator IS NULL OR length(operator) > 0);

CREATE TABLE specimen_exclusions (
    specimen_id  text PRIMARY KEY REFERENCES specimens (id) ON DELETE CASCADE,
    reason       text NOT NULL CHECK (length(trim(reason)) > 0),
    excluded_at  text NOT NULL,
    os_user      text NOT NULL
);
