"""``dequant``: the training-free correction (dequantize both images, rematch, subtract).

A decompressed image still tells, for each DCT coefficient of each 8x8 block of its own grid,
the quantization bin the true coefficient lay in. ``dequant`` estimates the coefficients within
their bins, rematches the pair and predicts the residual ``r_hat = d_c - d_dq``.

Modules and their public names, in the order of the pipeline:

- :mod:`.blocks`: the 8x8 block grid of an image, its DCT and quantization levels
  (``block_grid``, ``block_dct``, ``block_idct``, ``quantization_levels``, ``as_dn_image``,
  ``count_calibration``, ``pair_calibrations``).
- :mod:`.image`: a compressed image decoded once, what every dequantization of it reads
  (its DN, raw counts, grid, levels, table, prior: ``CompressedImage``,
  ``compressed_image``, ``compressed_pair``).
- :mod:`.counts`: which compression chain, and each compressed image's ground calibration
  for working in its raw counts (``product_calibration``, ``pair_count_calibrations``,
  ``check_chain``, ``CHAINS``).
- :mod:`.prior`: the Laplacian prior per frequency and activity class (``DequantPrior``,
  ``laplace_prior``, ``read_prior``, ``write_prior``).
- :mod:`.sample`: posterior draws of both images given their bins and the sensor noise
  (``posterior_pair``, ``posterior_draw``, ``sensor_noise_var``).
- :mod:`.cross`: each image dequantized given the other view (``cross_view_dequantize``,
  ``cross_view_disparity``).
- :mod:`.rematch`: dequantize, fit a prior, rematch (``dequantize``, ``conditional_mean``,
  ``fit_prior``, ``dequant_disparity``, ``fit_residual_weights``).
- :mod:`.covariates`, :mod:`.blend`: the per-table blend of the predictors by local
  contrast and brightness (``covariate_planes``, ``blend_weights``, ``blend_predict``).
- :mod:`.weights`: a table's fitted weights of the predictor planes and the calibrated
  disparity they give (``DequantWeights``, ``read_weights``, ``predictor_planes``,
  ``calibrated_dq``).
- :mod:`.pipeline`: one compressed pair through all of it, from one place: the rematch with
  a run's settings, then the calibrated disparity (``DequantSettings``, ``rematch_pair``,
  ``corrected_disparity``, ``decoded_pair``, ``cross_view_kwargs``, ``count_noise_var``). The
  dequant rule and apply call it.
- :mod:`.plots`: the blend weights as a figure.

Layer 4. May import: the foundation modules, :mod:`kaguyadem.io`,
:mod:`kaguyadem.compression`, :mod:`kaguyadem.stereo`, :mod:`kaguyadem.dem`; numpy, scipy,
OpenCV. Never torch.
"""
