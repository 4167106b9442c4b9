# wetdem: the batch service and its workers in one image.
#
#   docker build -f docker/Dockerfile -t wetdem .          (context: the repository root)
#   docker run -e WETDEM_API_TOKEN=... -e WETDEM_WORKER_TOKEN=... \
#       -p 127.0.0.1:8000:8000 -v wetdem-data:/data wetdem
#   docker run -e WETDEM_URL=https://... -e WETDEM_WORKER_TOKEN=... wetdem worker --concurrency 4
#
# The default command serves on 0.0.0.0, which wetdem refuses without WETDEM_API_TOKEN
# (every request but /healthz then needs `Authorization: Bearer <token>`) and
# WETDEM_WORKER_TOKEN (the workers' token, for /v1/worker/ only): set both. Workers need
# only the URL and the worker token: no database URL, no volume.
# See docker/README.md; docker/compose.yaml runs PostgreSQL, the API and N workers.

FROM python:3.11-slim

ARG WETDEM_UID=10001

ENV PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore \
    WETDEM_DATA_DIR=/data \
    NUMBA_CACHE_DIR=/opt/wetdem/numba-cache
# NUMBA_CPU_NAME=generic (uncomment, before the warm-up below) makes the kernel cache valid
# on any x86-64 CPU; without it the cache is for the build machine's CPU model and another
# CPU compiles once (~15 s) on its first job. Generic code ran 20-35 % slower here.
# ENV NUMBA_CPU_NAME=generic

# ffmpeg: the MP4 movies of /v1/jobs/{id}/movie.mp4 (GIFs need only pillow)
RUN apt-get update \
 && apt-get install -y --no-install-recommends ffmpeg \
 && rm -rf /var/lib/apt/lists/*

# the installable project only (pyproject needs README.md for its metadata) with the
# extras of a service and its workers (the web stack, PostgreSQL's driver, VTK for the
# exports), at the dependency versions of constraints.txt: numpy and numba are part of the
# engine identity, so this image's workers agree with a service installed from the same file
COPY pyproject.toml README.md constraints.txt /tmp/src/
COPY engine /tmp/src/engine
COPY service /tmp/src/service
COPY worker /tmp/src/worker
RUN pip install --no-cache-dir -c /tmp/src/constraints.txt "/tmp/src[service,vtk]" \
 && rm -rf /tmp/src \
 && useradd --uid "${WETDEM_UID}" --user-group --create-home --home-dir /home/wetdem \
        --shell /usr/sbin/nologin wetdem \
 && mkdir -p /data "${NUMBA_CACHE_DIR}" \
 && chown wetdem:wetdem /data "${NUMBA_CACHE_DIR}"

USER wetdem
WORKDIR /home/wetdem
# the examples, so that `docker run … wetdem submit examples/paper_sweep.toml` finds them
COPY --chown=wetdem:wetdem examples /home/wetdem/examples

# Compile every numba kernel (cache=True) into NUMBA_CACHE_DIR now, not at the first job:
# a tiny lubrication run, a tiny breakage run and the advance/energy/contacts entry points.
# Numba only uses a cache directory it can write to (it probes with a temporary file and
# otherwise falls back to compiling), so the directory is made writable for any runtime
# user (`docker run --user`, Kubernetes' random UIDs).
RUN python -c "import pathlib, shutil, tempfile, engine, matplotlib.pyplot; \
d = pathlib.Path(tempfile.mkdtemp()); \
lub = {'specimen': {'radii_mm': [3.0, 2.0], 'fractions': [1, 1], 'count': 30, 'width_mm': 30.0, 'seed': 1}, \
       'protocol': {'wet_at_mpa': [0.1], 'ramp_increment_mpa': 0.1, 'reference_curve': True, \
                    'wetting': {'kind': 'lubrication', 'friction': 0.286}, 'equilibrium': {'tolerance': 0.01}}}; \
brk = {'specimen': {'radii_mm': [5.0, 4.0, 3.0], 'fractions': [1, 1, 1], 'count': 30, 'width_mm': 45.0, 'seed': 2}, \
       'material': {'friction': 0.286, 'breakage': {'ref_strength_mpa': 10.0}}, \
       'protocol': {'wet_at_mpa': [0.6], 'ramp_increment_mpa': 0.2, \
                    'wetting': {'kind': 'breakage', 'ref_strength_mpa': 1.0}, 'equilibrium': {'tolerance': 3e-3}}}; \
[engine.run(s, d / f'{i}.h5', checkpoint=d / f'{i}.ckpt') for i, s in enumerate((lub, brk))]; \
m = engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0); \
s = engine.Scene([0.01, 0.0205], [0.01, 0.01], [0.005, 0.005], box=(0, 0.04, 0, 0.04)); \
engine.advance(s, m, 10, servo=engine.Servo(1e5), track_energy=True); engine.advance(s, m, 10); \
engine.energy(s, m); engine.contacts(s, m); engine.wall_contacts(s, m); shutil.rmtree(d); \
print('numba cache:', sum(1 for _ in pathlib.Path('${NUMBA_CACHE_DIR}').rglob('*.nbi')), 'kernels')" \
 && test -n "$(find "${NUMBA_CACHE_DIR}" -name '*.nbi' -print -quit)" \
 && chmod -R a+rwX "${NUMBA_CACHE_DIR}"

# The service's results/, checkpoints/, plots/ (and the SQLite database when
# WETDEM_DATABASE_URL is unset); results are recorded relative to it. A worker keeps only
# the files of the jobs it runs now here (or in any WETDEM_DATA_DIR of its own).
VOLUME ["/data"]

EXPOSE 8000

# /healthz on the port given to `serve --port` (or WETDEM_PORT, or 8000); a container
# running `worker` has no HTTP server and reports healthy while its process lives.
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD python -c "import os, sys, urllib.request; a = open('/proc/1/cmdline').read().split(chr(0)); sys.exit(0) if 'serve' not in a and 'up' not in a else urllib.request.urlopen('http://127.0.0.1:%s/healthz' % (a[a.index('--port') + 1] if '--port' in a else os.environ.get('WETDEM_PORT', '8000')), timeout=4)"

ENTRYPOINT ["wetdem"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
