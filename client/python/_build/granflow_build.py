"""The Python package's build backend (PEP 517), in the tree: `pip install
./client/python` needs nothing from an index (no setuptools download), so it
works offline in a virtual environment made with --system-site-packages on
Debian's python3-grpcio, python3-protobuf and python3-xarray.

It generates the gRPC stubs from proto/ (protoc --python_out, and
grpc_python_plugin for the service: the same as client/python/CMakeLists.txt
does for the build tree) and writes a wheel of the package with them.
"""
import base64
import hashlib
import os
import shutil
import subprocess
import tempfile
import zipfile

NAME = "granflow"
VERSION = "0.1.0"
HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # client/python
PROTO = os.path.normpath(os.path.join(HERE, "..", "..", "proto"))
PROTOS = ["granflow/v1/scene.proto", "granflow/v1/service.proto", "granflow/v1/engine_report.proto"]
# h5py is needed too (granflow.load), but not declared: Debian's python3-h5py
# registers itself as "h5py.-debian-h5py-serial", which no requirement
# "h5py" matches, so declaring it would make pip fetch one.
DEPENDS = ["numpy", "grpcio", "protobuf"]
EXTRAS = {"xarray": ["xarray", "pandas"], "progress": ["tqdm"], "view": ["aiohttp"]}

METADATA = f"""Metadata-Version: 2.1
Name: {NAME}
Version: {VERSION}
Summary: Submit scenes to a granflow DEM server, watch them run, fetch and open their results
Requires-Python: >=3.9
""" + "".join(f"Requires-Dist: {d}\n" for d in DEPENDS) + "".join(
    f"Provides-Extra: {e}\n" + "".join(f'Requires-Dist: {d}; extra == "{e}"\n' for d in ds)
    for e, ds in EXTRAS.items())
WHEEL = f"""Wheel-Version: 1.0
Generator: granflow_build {VERSION}
Root-Is-Purelib: true
Tag: py3-none-any
"""
ENTRY_POINTS = "[console_scripts]\ngranflow-view = granflow.view:main\n"


def _tool(name):
    path = shutil.which(name)
    if path is None:
        raise RuntimeError(f"granflow_build: {name} is not on PATH (Debian: protobuf-compiler, "
                           "protobuf-compiler-grpc; scripts/setup.sh installs them)")
    return path


def _stubs(out):
    """protoc's Python stubs of proto/ into `out` (granflow/v1/...)."""
    if not os.path.isdir(PROTO):
        raise RuntimeError(f"granflow_build: no proto/ at {PROTO}: build from the repository's tree")
    subprocess.run([_tool("protoc"), "-I", PROTO, f"--python_out={out}", f"--grpc_python_out={out}",
                    f"--plugin=protoc-gen-grpc_python={_tool('grpc_python_plugin')}", *PROTOS],
                   check=True, cwd=PROTO)


def _files():
    """(path in the wheel, path on disk) of the package's sources."""
    root = os.path.join(HERE, NAME)
    for dirpath, _, names in os.walk(root):
        if "__pycache__" in dirpath:
            continue
        for n in sorted(names):
            if n.endswith((".pyc", ".pyo")):
                continue
            full = os.path.join(dirpath, n)
            yield os.path.relpath(full, HERE).replace(os.sep, "/"), full


def _record_line(arcname, data):
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{arcname},sha256={digest},{len(data)}"


def get_requires_for_build_wheel(config_settings=None):
    return []


def get_requires_for_build_sdist(config_settings=None):
    return []


def prepare_metadata_for_build_wheel(metadata_directory, config_settings=None):
    info = os.path.join(metadata_directory, f"{NAME}-{VERSION}.dist-info")
    os.makedirs(info, exist_ok=True)
    for name, text in (("METADATA", METADATA), ("WHEEL", WHEEL), ("entry_points.txt", ENTRY_POINTS)):
        with open(os.path.join(info, name), "w") as f:
            f.write(text)
    return os.path.basename(info)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    wheel = f"{NAME}-{VERSION}-py3-none-any.whl"
    info = f"{NAME}-{VERSION}.dist-info"
    records = []
    with tempfile.TemporaryDirectory() as gen, \
            zipfile.ZipFile(os.path.join(wheel_directory, wheel), "w", zipfile.ZIP_DEFLATED) as z:
        _stubs(gen)
        entries = list(_files())
        for dirpath, _, names in os.walk(os.path.join(gen, NAME)):
            for n in sorted(names):
                full = os.path.join(dirpath, n)
                entries.append((os.path.relpath(full, gen).replace(os.sep, "/"), full))
        for arcname, full in sorted(entries):
            with open(full, "rb") as f:
                data = f.read()
            z.writestr(arcname, data)
            records.append(_record_line(arcname, data))
        for name, text in (("METADATA", METADATA), ("WHEEL", WHEEL), ("entry_points.txt", ENTRY_POINTS)):
            data = text.encode()
            z.writestr(f"{info}/{name}", data)
            records.append(_record_line(f"{info}/{name}", data))
        records.append(f"{info}/RECORD,,")
        z.writestr(f"{info}/RECORD", "\n".join(records) + "\n")
    return wheel


def build_sdist(sdist_directory, config_settings=None):
    raise RuntimeError("granflow_build: no sdist (the package is built from the repository's tree, "
                       "with proto/ beside it)")
