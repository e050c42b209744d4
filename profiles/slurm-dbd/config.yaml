# Snakemake workflow profile: kaguya-dem on a Slurm cluster WITH accounting (slurmdbd), so
# that job states come from `sacct`, which copes better than squeue with thousands of jobs.
#
#   pip install 'kaguyadem[slurm]'        # snakemake-executor-plugin-slurm 2.8
#   snakemake --workflow-profile profiles/slurm-dbd --configfile config/paper.yaml
#
# Check first that `sacct -X -n -S now-1hours` answers without an error on the login node;
# without slurmdbd sacct fails and the executor waits forever: use profiles/slurm there.
# This file is profiles/slurm/config.yaml with another status command; keep the two in step
# (tests/slurm/test_profiles.py checks that nothing else differs). Comments on every setting
# are in profiles/slurm/config.yaml.

executor: slurm
jobs: 100                 # at most this many Slurm jobs queued or running at once
latency-wait: 60          # seconds to wait for outputs to appear on a shared file system
rerun-incomplete: true    # a job killed by Slurm (timeout, preemption) is redone, not trusted
retries: 2                # resubmit a failed job twice (node failures, preemption)
printshellcmds: true

# Job status: sacct reads slurmdbd's accounting database.
slurm-status-command: sacct
slurm-init-seconds-before-status-checks: 20

# Resources: mem_mb is memory per job (sbatch --mem), runtime is minutes (sbatch -t),
# threads come from the rules (sbatch --cpus-per-task).
default-resources:
  mem_mb: 4000
  runtime: 60
  # slurm_account: "myproject"
  # slurm_partition: "cpu"

# Per-rule sizes at PAPER SCALE (~70 pairs x 32 quantization tables, TC images of
# 3208 x 4656 px). ALL NUMBERS BELOW ARE ESTIMATES until replaced by measured ones
# (docs/slurm.md has the table). The rules' own resources are sized for a workstation; these
# replace them on the cluster. Threads stay as the rules set them (sbatch --cpus-per-task).
# Basis: one TC image as float32 is 3208 * 4656 * 4 B = 60 MB; a pair with masks, quality and
# disparity maps ~0.4 GB; a dense matcher's cost volume over ~64 candidates is
# 15 Mpx * 64 * 2 B = 1.9 GB plus pyramids and buffers, ~8 GB peak per disparity job; each
# estimate then has ~2x headroom. Runtimes assume ~1-3 min of compute per full-scene job.
set-resources:
  synthesize:        # synthetic scenes (the default catalogue; not used with real data)
    mem_mb: 2000
    runtime: 20
  select_pairs:      # label/catalogue tables only
    mem_mb: 2000
    runtime: 15
  compress:          # one pair through one quantization table (DCT, quantize, IDCT)
    mem_mb: 4000
    runtime: 20
  disparity:         # dense matching of one full pair (uncompressed or one table)
    mem_mb: 16000
    runtime: 60
  shift_experiment:  # known-shift experiment on a few scenes
    mem_mb: 8000
    runtime: 60
  dequant_prior:     # the dequantization prior of one table (training pairs' images)
    mem_mb: 8000
    runtime: 30
  dequant:           # dequantize one compressed pair and rematch it
    mem_mb: 16000
    runtime: 60
  dequant_gain:      # the dequant residual's gain of one table (training pairs' rasters)
    mem_mb: 8000
    runtime: 15
  tile:              # rectify one compressed pair and cut it into tiles
    mem_mb: 8000
    runtime: 30
  tile_index:        # one table over all shards (~70 x 32 of them)
    mem_mb: 8000
    runtime: 30
  train:             # residual network: one GPU (sbatch --gpus=1)
    gpu: 1
    # Sites that want --gres: replace `gpu: 1` by  gres: "gpu:1"  (never both).
    # A GPU partition:  slurm_partition: "gpu";  a GPU model:  gpu_model: "a100".
    # Training on CPU on purpose (train.device: cpu)? Delete `gpu: 1` from your copy.
    mem_mb: 32000
    runtime: 720
  infer:             # predict the residual of the test tiles (CPU; add `gpu: 1` to use one)
    mem_mb: 16000
    runtime: 60
  evaluate:          # residual statistics over all test tiles
    mem_mb: 16000
    runtime: 60
  infer_scene:       # residual of one full scene (CPU; add `gpu: 1` to use one)
    mem_mb: 16000
    runtime: 120
  dem:               # disparity -> height grid for one pair
    mem_mb: 8000
    runtime: 30
  dem_compare:       # DEM errors and hillshade of one pair and table
    mem_mb: 8000
    runtime: 30
  dem_summary:       # one table over all pairs
    mem_mb: 2000
    runtime: 15
  apply_pair:        # correct one user-supplied pair end to end (CPU)
    mem_mb: 16000
    runtime: 120
  pair_products:     # pair a folder of compressed products (reads every image once)
    mem_mb: 4000
    runtime: 60
  apply_folder_pair: # correct one full-frame pair of the folder, with its products (CPU)
    mem_mb: 16000
    runtime: 60
  apply_summary:     # one table over the folder's pairs
    mem_mb: 1000
    runtime: 10
  dequantize_pair:   # the dequantized products of one pair of the folder
    mem_mb: 8000
    runtime: 30
  disparity_sheet:   # the report's disparity figure of one pair (all tables)
    mem_mb: 2000
    runtime: 10
  dem_map:           # every DEM of one test pair map-projected (point2dem-style gridding)
    mem_mb: 8000
    runtime: 30
  dem_reference:     # the SLDEM-like reference of one test pair and the alignments to it
    mem_mb: 4000
    runtime: 15
  dem_alignment_summary: # one alignment table over the test pairs
    mem_mb: 2000
    runtime: 10
  uncertainty_fit:   # the height-uncertainty calibration on the training pairs
    mem_mb: 8000
    runtime: 30
  dem_uncertainty:   # the 1-sigma height rasters of one test pair
    mem_mb: 8000
    runtime: 30
  uncertainty_summary: # one coverage table over the test pairs
    mem_mb: 2000
    runtime: 10
  apply_map:         # the apply DEM map-projected, aligned to dem.reference
    mem_mb: 8000
    runtime: 30
  apply_folder_map:  # one folder pair's DEM map-projected and aligned (full frame)
    mem_mb: 8000
    runtime: 30
  apply_footprints:  # footprints.geojson of the folder's pairs
    mem_mb: 2000
    runtime: 10
  report:            # summary tables and figures over all pairs
    mem_mb: 8000
    runtime: 30
