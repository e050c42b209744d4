"""Digital elevation models from TC stereo disparity: heights, shading, metrics, figures.

Modules and their public names:

- :mod:`.height`: the parallax arithmetic (``height_from_disparity``,
  ``disparity_from_height``) and the best-fit plane of a relative DEM (``remove_plane``).
- :mod:`.label`: what a product's label knows of the geometry: altitude, ground sample
  distance, the sign of the moving direction, the datum and the georeference
  (``altitude_km``, ``label_gsd_m``, ``disparity_to_height``, ``georef``).
- :mod:`.shade`: slope and hillshade (``slope_deg``, ``hillshade``, ``hillshade_bytes``,
  ``write_hillshade_geotiff``).
- :mod:`.metrics`: DEM errors against a reference, overall and by DN band
  (``nmad``, ``dem_metrics``, ``dem_metrics_by_band``, ``error_maps``, ``local_mean_dn``).
- :mod:`.plots`: hillshade panels and error maps (``plot_hillshades``, ``plot_error_maps``).

Layer 2. May import: the foundation modules, :mod:`kaguyadem.io`; numpy, scipy, matplotlib.
"""
