"""Plausible ranges for imported values (docs/import-formats.md, docs/volumetrics.md). A value outside is refused with the
range in the message; a value inside the range but outside the standard's tolerance is
imported with a warning."""

MOULD_DIAMETERS_MM = (100.0, 101.6, 150.0)
DIAMETER_TOLERANCE_MM = 0.5
HEIGHT_RANGE_MM = (30.0, 200.0)
HEIGHT_RISE_TOLERANCE_MM = 0.1
"""A log's height may tick up by one reading step (0.1 mm) from noise, never more."""
PRESSURE_RANGE_KPA = (300.0, 900.0)
"""Outside this the value is surely in the wrong unit or mistyped."""
PRESSURE_NOMINAL_KPA, PRESSURE_TOLERANCE_KPA = 600.0, 18.0
ANGLE_RANGE_DEG = (0.5, 2.5)
ANGLE_NOMINALS_DEG, ANGLE_TOLERANCE_DEG = (1.16, 1.25), 0.03
SPECIFIC_GRAVITY_RANGE = (1.5, 3.5)
PCT_GMM_RANGE = (50.0, 105.0)
"""Compactor-reported %Gmm: above 100 happens only with a wrong Gmm, so up to 105 is kept
(flagged) rather than refused; below 50 is not an asphalt specimen."""
COMPACTION_TEMPERATURE_RANGE_C = (80.0, 220.0)
"""Hot and warm mixes compact between about 100 and 180 °C; outside this range the value is
surely in °F or mistyped."""
MASS_RANGE_G = (500.0, 15000.0)
EARLIEST_COMPACTION_DATE = "1950-01-01"
"""No compaction date is earlier (gyratory compactors came after); the latest plausible one
is tomorrow (a day of slack for time zones): year 1 or 9999 is a typo or an unfilled cell."""
MAX_GYRATIONS = 10_000
BINDER_CONTENT_RANGE_PCT = (0.5, 15.0)
CALIBRATION_FACTOR_RANGE_PCT = (-2.0, 4.0)
"""An ignition oven's calibration factor (AASHTO T 308), % by mass of mix: typically a few
tenths; outside this range the value is surely a binder content or mistyped."""
BINDER_VISCOSITY_RANGE_PA_S = (0.001, 1000.0)
GB_RANGE = (0.95, 1.15)
SSD_ABSORPTION_LIMIT_PCT = 2.0
"""Above 2 % water absorption the SSD method is not valid (use T 331 / T 275)."""
CORRECTION_FACTOR_RANGE = (0.95, 1.05)
"""Plausible correction factor C = Gmb measured/Gmb estimated at the final gyration (AASHTO
T 312). Gmb estimated treats the specimen as a smooth cylinder, so its surface texture moves C
off 1 by a few per cent (0.985 on the sample data); a C off by more than 5 % means a wrong
number: a mass mistyped by a digit, a final height 6 mm off (inches, a wrong row), another
specimen's Gmb. Outside this range the specimen is imported with a warning naming it."""
GMM_D2S = 0.014
"""Single-operator acceptable range of two Rice results (check: overridable)."""
GMB_D2S = 0.02
"""Single-operator acceptable range of two SSD results (check: overridable)."""

# Ranges every stored number must fall in (labtool.importers.guards checks each record,
# whatever reader made it; docs/import-formats.md "Limits" lists them). Far wider than any
# real mix: they stop mistyped units and absurd values (1e300 gyrations, a 5e-324 mm sieve).
NMAS_RANGE_MM = (1.0, 100.0)
SIEVE_RANGE_MM = (0.01, 150.0)
TRAFFIC_RANGE_MESAL = (0.0, 1000.0)
NDES_RANGE = (1, 1000)
R50_RANGE_MM = (0.001, 100.0)
DIAMETER_RANGE_MM = (50.0, 250.0)
GRAVITY_MASS_RANGE_G = (0.0, 50_000.0)
"""Masses of the Rice (Gmm) and SSD (Gmb) tests: sample, in water, flask with water."""
ABSORPTION_RANGE_PCT = (0.0, 100.0)
