# clshade: every target sets up its own virtual environment from PyPI.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench intel clean offscreen-gl

# extras dask and animate: the tests of clshade.batch on a Dask LocalCluster and of the MP4/GIF writers
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench,dask,animate]'
	touch $@

demo: $(STAMP)
	$(PY) -m clshade.demo --out out/demo

test: $(STAMP) offscreen-gl
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m bench

# Intel's oneAPI OpenCL CPU runtime from PyPI (clshade registers it with the ICD loader on import)
intel: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench,intel]'
	$(PY) -m clshade.cli devices

# pyvista draws off screen (tests, `clshade compare`) through VTK's EGL or OSMesa
# back end, which needs Mesa's libraries at run time; a bare machine may lack them.
# If pyvista cannot take an off-screen screenshot and we are root with apt-get,
# install them; otherwise say what is missing and go on.
GL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libopengl0 libosmesa6
GL_PROBE := import pyvista as pv; p = pv.Plotter(off_screen=True, window_size=(8, 8)); p.screenshot(); p.close()

offscreen-gl: $(STAMP)
	@if $(PY) -c "$(GL_PROBE)" >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing Mesa for off-screen pyvista: $(GL_PACKAGES)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(GL_PACKAGES); \
	else \
	  echo "warning: pyvista cannot draw off screen here; install Mesa ($(GL_PACKAGES) on Debian)" >&2; \
	fi

clean:
	rm -rf $(VENV) out build dist *.egg-info
