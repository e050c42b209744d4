"""Digital elevation models from TC stereo disparity: heights, shading, metrics, figures.

Modules and their public names:

- :mod:`.height`: the parallax arithmetic (``height_from_disparity``,
  ``disparity_from_height``) and the best-fit plane of a relative DEM (``remove_plane``).
- :mod:`.geometry`: a product's stereo geometry from its label: metres per line (ground
  speed x line interval) and per sample, the emission angles of both views on the curved
  Moon, the signed metres of height per px of disparity, the georeference
  (``label_geometry``, ``StereoGeometry``, ``emission_deg``, ``slant_range_m``,
  ``stereo_height_m_per_px``, ``disparity_to_height``, ``georef``).
- :mod:`.shade`: slope and hillshade (``slope_deg``, ``hillshade``, ``hillshades``,
  ``hillshade_bytes``, ``write_hillshade_geotiff``).
- :mod:`.metrics`: DEM errors against a reference, overall and by DN band
  (``nmad``, ``dem_metrics``, ``dem_metrics_by_band``, ``error_maps``, ``local_mean_dn``).
- :mod:`.plots`: hillshade panels and error maps (``plot_hillshades``, ``plot_error_maps``,
  ``plot_map_hillshade``, ``FIGURE_PX``).
- :mod:`.mapproj`: map projection of a TC1-geometry DEM, as ASP point2dem (``projection_crs``,
  ``image_to_lonlat``, ``lonlat_to_image``, ``terrain_rows``, ``lonlat_to_map``,
  ``map_to_lonlat``, ``pixel_centres_on_map``, ``map_project``, ``MapGrid``).
- :mod:`.align`: co-registration to a reference DEM and its statistics, as ASP pc_align and
  geodiff (``fit_alignment``, ``Alignment``, ``difference_stats``, ``alignment_columns``,
  ``ALIGNMENT_COLUMNS``).
- :mod:`.reference`: an SLDEM2015-like reference from a truth, and the truth in its frame
  (``sldem_like_reference``, ``truth_in_reference_frame``).
- :mod:`.uncertainty`: the calibrated 1-sigma height uncertainty from the matcher's sigma
  and the compression residual of the table and local DN, its fit and coverage
  (``KindParams``, ``UncertaintyModel``, ``Sample``, ``table_step_dn``, ``height_sigma_m``,
  ``fit_kind``, ``compression_excess``, ``fit_compression_term``, ``coverage_by_band``,
  ``band_index``, ``KINDS``).
- :mod:`.footprint`: a product's footprint as a valid lon/lat GeoJSON polygon, cut at the
  antimeridian, closed through a pole (``footprint_lonlat``, ``footprint_geometry``,
  ``feature_collection``).

Layer 2. May import: the foundation modules, :mod:`kaguyadem.io`; numpy, scipy, matplotlib,
pyproj, affine, shapely.
"""
