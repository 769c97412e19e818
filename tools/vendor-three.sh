#!/usr/bin/env bash
# Rebuild the vendored three.js bundle from the npm registry (the only step that needs npm).
#   tools/vendor-three.sh [VERSION] [BVH_VERSION]
# It bundles the classes the editor's 3D view uses, plus OrbitControls and three-mesh-bvh's MeshBVH
# (painting: fast rays and brush queries on big scans), into one minified IIFE that sets the global
# MagnetophoreticTHREE (loaded lazily when the tab opens, so other pages pay nothing).
set -euo pipefail
VERSION="${1:-0.187.0}"
BVH_VERSION="${2:-0.10.0}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="$ROOT/octoprint_magnetophoretic/static/vendor/three"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
cd "$WORK"
npm init -y >/dev/null
npm install --no-audit --no-fund --silent "three@$VERSION" "three-mesh-bvh@$BVH_VERSION" esbuild@0.25
cat > entry.js <<'JS'
export {
  AmbientLight, Box3, BufferAttribute, BufferGeometry, Color, DirectionalLight, DoubleSide, Float32BufferAttribute,
  GridHelper, Group, HemisphereLight, LineBasicMaterial, LineSegments, Mesh, MeshBasicMaterial,
  MeshStandardMaterial, PerspectiveCamera, Scene, Sphere, Vector3, WebGLRenderer, EdgesGeometry, BoxGeometry,
  Raycaster, Vector2, Triangle
} from 'three';
export { OrbitControls } from 'three/addons/controls/OrbitControls.js';
export { MeshBVH, acceleratedRaycast } from 'three-mesh-bvh';
JS
npx esbuild entry.js --bundle --minify --format=iife --global-name=MagnetophoreticTHREE --legal-comments=inline \
  --outfile="$OUT/three.min.js"
{ cat node_modules/three/LICENSE; printf '\n--- three-mesh-bvh ---\n'; cat node_modules/three-mesh-bvh/LICENSE; } > "$OUT/LICENSE"
printf 'three@%s\nthree-mesh-bvh@%s\n' "$VERSION" "$BVH_VERSION" > "$OUT/VERSION"
ls -la "$OUT"
