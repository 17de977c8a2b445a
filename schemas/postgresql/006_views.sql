-- labtool store on PostgreSQL, schema version 6: the translation of ../006_views.sql, which
-- PostgreSQL reads as written (the same text; tests/test_pg_schema.py compares what the views
-- compute on both engines). Views that compute results from the raw rows, so that any
-- client (psql, a spreadsheet's database link) sees %Gmm and phi_mix, not only heights
-- and masses. Nothing is stored: every read recomputes, as labtool's own code does
-- (docs/volumetrics.md, "Specific gravities and density per gyration"); 'labtool check'
-- verifies that the views and the Python computation agree.

-- Gmm of a mix: the mean of its Rice results (AASHTO T 209).
CREATE VIEW mix_gmm AS
SELECT mix_id, avg(gmm) AS gmm, count(*) AS n_results, max(gmm) - min(gmm) AS range_gmm
FROM gmm_results
GROUP BY mix_id;

-- One row per specimen and recorded gyration (AASHTO T 312):
--   gmb_est(N) = W_m / (pi·d²/4·h_N) / gamma_w, volume in cm³ (mm³/1000), gamma_w = 1 g/cm³;
--   C = Gmb_measured / gmb_est(N_final) (N_final: the last recorded gyration; C = 1 without
--   a measured Gmb); pct_gmm(N) = 100·C·gmb_est(N)/Gmm; phi_mix(N) = pct_gmm(N)/100.
-- Curve-only specimens (the compactor software already converted heights) give the
-- reported %Gmm and no height or gmb_est. Without a Gmm for the mix, pct_gmm is NULL.
CREATE VIEW curves AS
WITH specimen_base AS (
    SELECT s.id AS specimen_id, s.mix_id, s.curve_kind, s.mass_g, s.diameter_mm, b.gmb, m.gmm,
           (SELECT g.height_mm FROM gyrations g WHERE g.specimen_id = s.id ORDER BY g.n DESC LIMIT 1) AS height_final_mm
    FROM specimens s
    LEFT JOIN gmb_results b ON b.specimen_id = s.id
    LEFT JOIN mix_gmm m ON m.mix_id = s.mix_id
),
density AS (
    SELECT sb.specimen_id, sb.mix_id, sb.curve_kind, sb.gmb, sb.gmm, g.n AS gyration, g.height_mm,
           g.pct_gmm_reported,
           sb.mass_g / (3.141592653589793 * (sb.diameter_mm * sb.diameter_mm) / 4.0 * g.height_mm / 1000.0)
               / 1.0 AS gmb_est,
           coalesce(sb.gmb / (sb.mass_g / (3.141592653589793 * (sb.diameter_mm * sb.diameter_mm) / 4.0
               * sb.height_final_mm / 1000.0) / 1.0), 1.0) AS correction
    FROM specimen_base sb
    JOIN gyrations g ON g.specimen_id = sb.specimen_id
),
corrected AS (
    SELECT specimen_id, mix_id, gyration,
           CASE WHEN curve_kind = 'heights' THEN height_mm END AS height_mm,
           CASE WHEN curve_kind = 'heights' THEN gmb_est END AS gmb_est,
           CASE WHEN curve_kind = 'pct_gmm' THEN pct_gmm_reported
                ELSE 100.0 * correction * gmb_est / gmm END AS pct_gmm
    FROM density
)
SELECT specimen_id, mix_id, gyration, height_mm, gmb_est, pct_gmm, pct_gmm / 100.0 AS phi_mix
FROM corrected;

-- One row per specimen: its gravities, the correction factor, the range of the log, and
-- %Gmm at the first and last recorded gyration and at the mix's own Ndes (NULL when the mix
-- gives no Ndes or the log has no row at it; labtool's volumetrics also reads levels from
-- the traffic in a criteria set and interpolates between rows).
CREATE VIEW specimen_summary AS
WITH ends AS (
    SELECT specimen_id, min(gyration) AS n_first, max(gyration) AS n_final, count(*) AS n_rows
    FROM curves
    GROUP BY specimen_id
)
SELECT s.id AS specimen_id, s.mix_id, s.curve_kind, s.mass_g, s.diameter_mm, s.compacted_on,
       b.gmb, m.gmm, b.absorption_pct,
       CASE WHEN s.curve_kind = 'heights' AND b.gmb IS NOT NULL THEN b.gmb / last.gmb_est END AS correction,
       e.n_first, e.n_final, e.n_rows, last.height_mm AS height_final_mm,
       first.pct_gmm AS pct_gmm_first, last.pct_gmm AS pct_gmm_final,
       x.ndes, at_ndes.pct_gmm AS pct_gmm_ndes
FROM specimens s
JOIN mixes x ON x.id = s.mix_id
LEFT JOIN gmb_results b ON b.specimen_id = s.id
LEFT JOIN mix_gmm m ON m.mix_id = s.mix_id
LEFT JOIN ends e ON e.specimen_id = s.id
LEFT JOIN curves first ON first.specimen_id = s.id AND first.gyration = e.n_first
LEFT JOIN curves last ON last.specimen_id = s.id AND last.gyration = e.n_final
LEFT JOIN curves at_ndes ON at_ndes.specimen_id = s.id AND at_ndes.gyration = x.ndes;
