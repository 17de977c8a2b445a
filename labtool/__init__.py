"""labtool: SGC compaction data, volumetrics and the hybrid compaction model for asphalt labs."""

__version__ = "0.1.0"
