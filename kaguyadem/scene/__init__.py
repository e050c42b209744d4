"""Synthetic TC stereo scenes with a known truth: terrain, albedo, rendering, sensor, products.

Modules and their public names:

- :mod:`.synth`: one pair, step by step (``make_pair``, ``make_terrain``, ``SyntheticPair``,
  ``terrain_latlon``: where the generator put the terrain seen at each TC1 pixel).
- :mod:`.layout`: where a scene lies on its fine ground grid (``make_layout``, ``Layout``,
  ``scene_geometry``).
- :mod:`.terrain`: fractal relief and crater populations (``fractal_relief``, ``crater_population``,
  ``stamp_craters``).
- :mod:`.albedo`: regional albedo, regolith texture and crater halos (``albedo_field``).
- :mod:`.render`: illumination, cast shadows and the two push-broom views (``render_view``,
  ``sun_vector``, ``lunar_lambert``).
- :mod:`.sensor`: exposure, shot and read noise and the 10-bit A/D (``expose``,
  ``sensor_dn``); with the ground calibration, the onboard and ground chain to L2B0 DN
  (``sensor_l2b0``, ``draw_ground_calibration``, ``auto_exposure_mode``,
  ``calibrated_sensor_step``, ``l2b0_dn_per_count``).
- :mod:`.texture`: texture scenes, whose radiance is a real lunar image (``texture_field``,
  ``load_texture``, ``check_texture``, ``bundled_textures``, ``resolve_texture_path``,
  ``texture_source``).
- :mod:`.labels`: the PDS3 labels of a synthetic pair (``pair_labels``, ``product_id``,
  ``footprint_corners``, ``ground_latlon``: the generator's ground frame).
- :mod:`.products`: a pair written as PDS3 products with its truth GeoTIFFs and figure
  (``write_pair``, ``plot_pair``, ``write_calibration_files``).
- :mod:`.catalog`: the stratified catalog of scenes the workflow synthesizes
  (``make_catalog``, ``catalog_scene_params``, ``synthesize_scene``, ``pair_from_params``,
  ``texture_scene_params``, ``synthesize_texture_scene``, ``texture_of_scene``).

Layer 3. May import: the foundation modules, :mod:`kaguyadem.io`, :mod:`kaguyadem.dem`,
:mod:`kaguyadem.compression`; numpy, scipy, matplotlib.
"""
