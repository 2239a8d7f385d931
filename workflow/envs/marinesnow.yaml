# The software every rule runs, for `snakemake --sdm conda` (a cluster or machine without the
# project's .venv): Python 3.11, the exact pins of requirements.lock and this package. The
# default runs (make report, the tests) use .venv from tools/bootstrap.sh instead; both install
# the same pins. conda runs pip from this file's folder, so the paths are relative to it.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - libusb   # open3d links libusb-1.0
  - pip:
      - -r ../../requirements.lock
      - -e ../..
