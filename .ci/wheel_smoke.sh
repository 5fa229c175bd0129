#!/usr/bin/env bash
# The package as a user gets it: build the wheel, install it into a fresh venv
# outside the checkout and, from a temporary folder, run the commands on the
# bundled stage (stages/demo.usda and its dome texture, copied there):
#
#   bake -> inspect (every mesh fresh) -> check (exit 0) -> render (a PNG)
#   plugin-path -> a plain pxr script (no prtusd import) knows PrtTransferAPI
#   a point of the input stage moved -> check exits 1 and inspect says stale
#   the plugin deleted from the installed package -> check exits 2, one line
#
# Run by .ci/run after `make test`; by hand: `.ci/wheel_smoke.sh` (PYTHON
# picks the interpreter, default python3). Dependencies come from PyPI or
# pip's cache. It prints the seconds it took; on failure, which step failed.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
PYTHON=${PYTHON:-python3}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/prtusd-wheel-smoke.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
START=$SECONDS

step() { echo "wheel_smoke: $*" >&2; }
fail() { echo "wheel_smoke: FAILED: $*" >&2; exit 1; }

# 1. The wheel, built from the files git knows (tracked, or new and not ignored),
#    so nothing left over in the checkout (build/, *.egg-info) slips in.
step "building the wheel"
mkdir -p "$WORK/wheel" "$WORK/run"
"$PYTHON" - "$ROOT" "$WORK/src" <<'EOF'
import os, shutil, subprocess, sys
root, dest = sys.argv[1:]
listed = subprocess.run(["git", "-C", root, "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                        capture_output=True, check=True).stdout
for name in filter(None, (os.fsdecode(n) for n in listed.split(b"\0"))):
    if os.path.isfile(os.path.join(root, name)):        # a tracked file deleted in the tree is left out
        os.makedirs(os.path.dirname(os.path.join(dest, name)), exist_ok=True)
        shutil.copy2(os.path.join(root, name), os.path.join(dest, name))
EOF
"$PYTHON" -m venv "$WORK/venv"
PY="$WORK/venv/bin/python"
PRTUSD="$WORK/venv/bin/prtusd"
"$PY" -m pip wheel --quiet --no-deps -w "$WORK/wheel" "$WORK/src"
WHEEL=$(ls "$WORK"/wheel/prtusd-*.whl)
"$PY" - "$WHEEL" <<'EOF' || fail "the wheel lacks files the package reads"
import sys, zipfile
names = set(zipfile.ZipFile(sys.argv[1]).namelist())
need = {"prtusd/py.typed", "prtusd/schemas/plugInfo.json", "prtusd/schemas/generatedSchema.usda",
        "prtusd/schemas/schema.usda", "prtusd/glsl/mesh.vert", "prtusd/glsl/shade.frag",
        "prtusd/glsl/sh.glsl", "prtusd/glsl/prt.glsl"}
missing = sorted(need - names)
if missing or not any(n.endswith(".dist-info/licenses/LICENSE") for n in names):
    sys.exit(f"missing: {missing or 'LICENSE'}")
print(f"wheel_smoke: {len(names)} files, schemas/glsl: "
      f"{sum(n.startswith(('prtusd/schemas/', 'prtusd/glsl/')) for n in names)}", file=sys.stderr)
EOF

step "installing $(basename "$WHEEL") into a fresh venv"
"$PY" -m pip install --quiet "$WHEEL"

# 2. From a folder outside the checkout: the installed package, not the source tree.
cd "$WORK/run"
mkdir env
cp "$ROOT/stages/demo.usda" demo.usda
cp "$ROOT/stages/env/sky.exr" env/sky.exr
where=$("$PY" -c "import prtusd; print(prtusd.__file__)")
case "$where" in "$WORK"/venv/*) ;; *) fail "prtusd imports from $where, not the venv" ;; esac

step "bake, inspect, check, render"
"$PRTUSD" bake demo.usda -o out/b.usda --resolution 32 --samples 16 --quiet
"$PRTUSD" inspect out/b.usda > inspect.txt
grep -q "4 meshes: 4 fresh, 0 stale, 0 missing, 0 unbaked" inspect.txt \
    || { cat inspect.txt >&2; fail "inspect does not call every mesh of the fresh bake fresh"; }
"$PRTUSD" check out/b.usda > check.txt || { cat check.txt >&2; fail "check fails on a fresh bake"; }
"$PRTUSD" render out/b.usda -o f.png --width 64 --quiet
"$PY" -c "import sys; d = open('f.png', 'rb').read(); sys.exit(d[:8] != b'\x89PNG\r\n\x1a\n')" \
    || fail "render wrote no PNG"

step "plugin-path for plain USD tools"
plugin=$("$PRTUSD" plugin-path)
case "$plugin" in "$WORK"/venv/*) ;; *) fail "plugin-path points outside the venv: $plugin" ;; esac
PXR_PLUGINPATH_NAME="$plugin" "$PY" - <<'EOF' || fail "a plain pxr process does not see PrtTransferAPI"
import sys
from pxr import Usd
stage = Usd.Stage.Open("out/b.usda")
assert stage.GetPrimAtPath("/World/Sphere").HasAPI("PrtTransferAPI")
definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("PrtTransferAPI")
assert definition is not None and definition.GetPropertyDocumentation("prt:transfer:file")
assert "prtusd" not in sys.modules
EOF

step "a stale bake fails check"
"$PY" - <<'EOF'
from pxr import Usd, UsdGeom
stage = Usd.Stage.Open("demo.usda")
points = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Sphere")).GetPointsAttr()
moved = list(points.Get())
moved[0] = moved[0] * 1.1
points.Set(moved)
stage.GetRootLayer().Save()
EOF
rc=0; "$PRTUSD" check out/b.usda > stale.txt || rc=$?
[ "$rc" -eq 1 ] || { cat stale.txt >&2; fail "check exits $rc on a stale bake, not 1"; }
grep -q "^ERROR /World/Sphere: stale" stale.txt || { cat stale.txt >&2; fail "check does not call the sphere stale"; }
"$PRTUSD" inspect out/b.usda | grep -q "/World/Sphere: stale" || fail "inspect does not call the sphere stale"

step "without its schema plugin every command refuses"
rm "$plugin/plugInfo.json"
for cmd in "check out/b.usda" "inspect out/b.usda" "render out/b.usda -o g.png"; do
    rc=0; "$PRTUSD" $cmd > refused.txt 2> refused.err || rc=$?
    [ "$rc" -eq 2 ] || fail "'prtusd $cmd' exits $rc without the schema plugin, not 2"
    [ "$(wc -l < refused.err)" -eq 1 ] && grep -q "schema plugin is missing" refused.err \
        || { cat refused.err >&2; fail "'prtusd $cmd' does not say in one line that the plugin is missing"; }
done

echo "wheel_smoke: ok in $((SECONDS - START)) s ($(basename "$WHEEL"))" >&2
