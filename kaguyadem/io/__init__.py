"""Files in and out: PDS3 products, Cloud-Optimized GeoTIFFs, atomic writes, previews, catalogs.

Modules and their public names:

- :mod:`.atomic`: a file exists whole or not at all (``atomic_path``, ``write_bytes``,
  ``write_text``, ``write_json``, ``write_csv``, ``save_figure``, ``save_npz``).
- :mod:`.pds`: TC Level-2B0 labels and images in stored DN (``read_label``, ``read_image``,
  ``write_product``, ``TCLabel``, ``to_radiance``).
- :mod:`.pvl_text`: PDS3 label text cut from a file, parsed by pvl once per text in a
  process, flattened (``parse_label_text``, ``label_text_from_bytes``, ``looks_like_label``,
  ``flatten``, ``plain``, ``unit_of``).
- :mod:`.radiometry`: the radiometric chain a label describes: exposure, calibration files,
  nominal DN per raw count (``Radiometry``, ``radiometry_of``, ``radiometry_keywords``,
  ``calibration_file_names``, ``EXPOSURE_MS``, ``RAD_CNV_COEF``).
- :mod:`.safety`: bounds on what a product may make the reader do, checked before parsing,
  opening and reading (``check_label_syntax``, ``image_file_name``, ``read_bounded``,
  ``MAX_LABEL_BYTES``, ``MAX_IMAGE_PIXELS``, ``MAX_IMAGE_BYTES``).
- :mod:`.geotiff`: COG GeoTIFFs in a lunar CRS (``write_geotiff``, ``read_geotiff``,
  ``lunar_crs``, ``geotransform_from_corners``, ``cog_threads``, ``DEFLATE_LEVEL``).
- :mod:`.preview`: disparity thumbnails and per-pair sheets (``disparity_preview``,
  ``disparity_sheet``).
- :mod:`.pairs`: scan a catalog folder and pair TC1/TC2 products by footprint overlap, the
  uncompressed ones or the compressed ones (``scan_catalog``, ``select_pairs``,
  ``read_pairs``, ``check_pair_labels``).
- :mod:`.rewrite`: a product written again with new pixels, its own label text kept and only
  the statistics, the sample type and a processing note changed (``rewrite_product``,
  ``is_rewritten``, ``REWRITTEN_KEYWORDS``, ``NOTE_KEYWORD``).
- :mod:`.isis`: ISIS3 cubes, the first band as float32 with special pixels as NaN
  (``read_cube``, ``is_cube``).
- :mod:`.images`: any single-band image as float32, whatever its format: PDS3, ISIS3 cube,
  TIFF, ``.npy``, PNG/PGM/JPEG (``read_any_image``).

Layer 1. May import: the foundation modules (:mod:`kaguyadem.errors`,
:mod:`kaguyadem.constants`), numpy, rasterio, pvl, OpenCV, matplotlib. Nothing else of
kaguyadem.
"""
