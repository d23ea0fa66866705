"""Running components: the episode step loop (``episode``), the checks on what each
component returns (``checks``), the method presets (``methods``) and the measurement of a
detector's calibration on the runner's own observation (``calibrate``).

Imports the scene model, the contract and :mod:`avskit.formats`; nothing above.
"""
