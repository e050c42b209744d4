"""Onboard DCT compression of TC images and its quantization tables.

Modules and their public names:

- :mod:`.jpeg`: the table registry (``table``, ``table_names``, ``set_registry_file``) and the
  8x8 DCT coder that simulates onboard compression (``compress``, ``dct_matrix``; given a calibration, the onboard chain on the raw counts).
- :mod:`.estimate`: the table of a compressed product from its image alone
  (``estimate_table``, ``resolve_table``).
- :mod:`.calibration`: the ground calibration between raw 10-bit counts and stored L2B0 DN,
  per column (``Calibration``, ``as_calibration``, ``read_calibration_files``, ``FILE_KEYS``,
  ``MAX_COUNT``).
- :mod:`.recover`: an image's calibration, and so its raw counts, from the image alone
  (``estimate_calibration``, ``column_levels``, ``column_lattice``, ``column_offsets``).
- :mod:`.lattice`: the lattice search behind the estimate (one quantization step per
  frequency from the decoded coefficients: ``frequency_evidence``, ``dc_offset_gain``).

Layer 1. May import: the foundation modules (:mod:`kaguyadem.errors`,
:mod:`kaguyadem.constants`), numpy, OpenCV, PyYAML. Nothing else of kaguyadem.
"""
