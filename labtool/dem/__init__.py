"""DEM of the gyratory compactor with LAMMPS (docs/dem.md): the rearrangement half of the
hybrid model, run offline to regenerate Eq. 7.

    scene.py     grains, particle mould (or the periodic cell), plates; the LAMMPS data file
                 and input script
    plugin/      the LAMMPS fix that moves the mould (true gyration), compiled by engine.py
    engine.py    finds LAMMPS (optional dependency set ``dem``), builds the plugin
    run.py       runs a scene gyration by gyration, resumable from restart files
    analysis.py  phi (global, core, wall layers) and escaped grains of a snapshot
    fit.py       Eq. 7 fits: the log form, Knight's form with A fixed, and free with intervals
    store.py     runs in the store and as JSON files (the shipped sweep)
"""
