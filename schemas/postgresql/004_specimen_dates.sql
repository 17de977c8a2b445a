-- labtool store on PostgreSQL, schema version 4: the translation of ../004_specimen_dates.sql
-- (a mix's specimens in compaction order and in id order).

CREATE INDEX specimens_mix_compacted ON specimens (mix_id, compacted_on, id);

DROP INDEX specimens_mix;
CREATE INDEX specimens_mix ON specimens (mix_id, id);
