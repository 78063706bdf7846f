"""Scenes and their table sets: ``scene`` parses and validates scene files (TOML), ``tableset``
holds :class:`TableSet` (the tables a scene needs, sampled per photon by material and
wavelength), ``table_accuracy`` measures a table's error against its profile and sizes a
table by it, ``build`` sizes and builds them from a database, ``io`` writes and reads
table-set files. It may import everything below it (foundation, measured, phase, spectral, database),
nothing above.
"""
