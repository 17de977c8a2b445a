-- labtool store on PostgreSQL, schema version 5: the translation of ../005_specimen_metadata.sql
-- (label/value rows of a height log that name no column of specimens, a JSON object).

ALTER TABLE specimens ADD COLUMN metadata text NOT NULL DEFAULT '{}' CHECK (json_valid(metadata) AND json_type(metadata) = 'object');
