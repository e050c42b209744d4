# Conda environment for `snakemake --sdm conda` (rules use the library from this checkout).
# UNTESTED: no conda channel is reachable from this project's machines or CI, so
# `snakemake --sdm conda` has never resolved or run it; pip + .venv (`make setup`) is the
# supported install (docs/usage.md, "Install"). Keep the pip list identical to
# [project.dependencies] in pyproject.toml (tests/test_envs.py checks it).
name: kaguyadem
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - pip
  - gdal
  - pip:
      - numpy>=1.26
      - scipy>=1.11
      - opencv-python-headless>=4.8
      - torch==2.13.0
      - rasterio>=1.3
      - affine>=2.3
      - pyproj==3.7.2
      - shapely==2.2.0
      - pandas>=2.0
      - pvl>=1.3
      - matplotlib>=3.8
      - tqdm>=4.66
      - safetensors>=0.4
      - pyyaml>=6.0
      - pillow>=10.0
      - diffusers>=0.30
      - snakemake[reports]>=9.0,<10
