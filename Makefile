# sdprep: set-up, demo, tests, lint. Everything runs from the project's own virtual environment.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.sdprep-installed
# torch first and pinned: a plain `torch` lets pip choose a newer multi-GB CUDA build.
TORCH ?= torch==2.13.0
PIP := $(BIN)/python -m pip

.PHONY: install demo test lint bench bench-scale gpu-check figures constraints clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c constraints.txt "$(TORCH)"
	$(PIP) install -q -c constraints.txt -e '.[all]'
	# nuscenes-devkit pins numpy<2 / Shapely~=2.0.3 and av2 declares torch, numba, kornia and the full
	# opencv-python; both run on the tested set above, so they come without their declared deps
	# (docs/install.md explains).
	$(PIP) install -q -c constraints.txt --no-deps nuscenes-devkit==1.2.0 av2==0.3.6
	$(BIN)/python -c "import nuscenes.map_expansion.map_api, av2.map.map_api, osmium, zarr, s3fs, moto.server, torch, sdprep_cli.main"
	touch $@

demo: install
	$(BIN)/sdprep demo --out sdprep-demo

# TEST_WORKERS processes (pytest-xdist), a test file per process so that its module fixtures are built once.
TEST_WORKERS ?= 2

test: install
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: install
	$(BIN)/python bench/bench_osm_import.py
	$(BIN)/python bench/bench_rasterize.py
	$(BIN)/python bench/bench_bev.py
	$(BIN)/python bench/bench_cameras.py
	$(BIN)/python bench/bench_vectors.py --keyframes 4000
	$(BIN)/python bench/bench_corrupt.py

# Every stage at the real dataset sizes (34,850 nuScenes samples on the four maps' real extents, a 10 M-node
# PBF, a 700-log av2 city): wall time, samples/s and peak RSS per process; tens of minutes, several GB of disk.
bench-scale: install
	$(BIN)/python bench/bench_scale.py
	$(BIN)/python bench/bench_vectors.py

# The paper's model on CUDA: train (AMP), torchrun over every GPU (NCCL) for train and evaluate, AMP
# training samples/s, per-variant FPS at batch 1 and peak memory beside the paper's V100 figures (an
# estimated 5-7 minutes); one JSON report (gpu_check.json), exit 1 on a failure; without CUDA one line
# and exit 0 (docs/model.md).
gpu-check: install
	$(BIN)/python bench/gpu_check.py --out gpu_check.json

# The docs' figures from generated worlds (model_predictions.png needs an experiment workdir:
# python docs/figures/make_model_figure.py WORKDIR).
figures: install
	$(BIN)/python docs/figures/make_frames_figure.py
	$(BIN)/python docs/figures/make_synthetic_figure.py
	$(BIN)/python docs/figures/make_align_figure.py
	$(BIN)/python docs/figures/make_tiles_figure.py
	$(BIN)/python docs/figures/make_verify_figures.py

lint: install
	$(BIN)/ruff check sdprep cli tests docs bench
	$(BIN)/mypy
	# cli/ is installed as sdprep_cli: mypy finds it under that name through a link in build/
	mkdir -p build/mypy-path && ln -sfn ../../cli build/mypy-path/sdprep_cli
	MYPYPATH=build/mypy-path $(BIN)/mypy -p sdprep_cli
	$(BIN)/mypy bench

constraints: install
	{ sed -n '1,3p' constraints.txt; $(PIP) freeze --exclude-editable | sed 's/^torch==\([0-9.]*\)+cpu$$/torch==\1/'; } > constraints.new
	mv constraints.new constraints.txt

clean:
	rm -rf $(VENV) sdprep-demo .pytest_cache .mypy_cache .ruff_cache
