#!/usr/bin/env bash
# Benchmarks every structure on real photon maps: renders each shipped photon scene for
# one short pass with `--dump-photons`, cuts the largest volume map and the largest
# surface map (caustic or global) of each out of the dump, and runs `hashbeam bench` on
# each of them (interleaved rounds, verified against brute force).
#
#   scripts/photon_maps.sh [SCENE...]      default: cornell_fog room light_guide smoke
#
# The maps are regenerated, not committed: a dump is deterministic (fixed seed) and takes
# seconds per scene, where committed copies big enough to be worth benchmarking would be
# megabytes. Environment (defaults in brackets):
#   OUT      directory of the dumps, maps, tables and JSON reports [target/photon_maps]
#   HASHBEAM the binary [target/release/hashbeam, built when missing]
#   PASSES   photon passes of the dump render (the maps are the last pass's) [1]
#   PHOTONS  photons emitted per pass [the count the shipped scene set before it left
#            its counts to the automatic balance: cornell_fog and smoke 200000, room
#            and light_guide 150000, fire 200000; so the maps keep their sizes]
#   THREADS  bench --threads [2]
#   QUERIES  bench --queries [2e4]
#   ROUNDS   bench --rounds [5]
#   INDEX    bench --index [kdtree,grid,bvh,hashtree,kiddo: brute is the --verify oracle]
#   BENCH_ARGS  more bench arguments, e.g. "--photon-order morton"
#   DUMP_ONLY=1 dump and cut the maps, no bench
#   REVERSE=1  also render one pass with the reverse integrator (the paper's own mode:
#            camera points stored, light paths query them) at the scene's own resolution
#            and bench its largest camera-point volume and surface maps too
#            (roles reverse-volume and reverse-surface)
# Exit status: 1 when a render or a bench fails (a --verify mismatch included).
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${OUT:-$root/target/photon_maps}
bin=${HASHBEAM:-$root/target/release/hashbeam}
passes=${PASSES:-1}
threads=${THREADS:-2}
queries=${QUERIES:-2e4}
rounds=${ROUNDS:-5}
index=${INDEX:-kdtree,grid,bvh,hashtree,kiddo}
scenes=("$@")
[[ ${#scenes[@]} -gt 0 ]] || scenes=(cornell_fog room light_guide smoke)

if [[ ! -x $bin ]]; then
  (cd "$root" && cargo build --release --bin hashbeam)
fi
mkdir -p "$out"

# first_vertices IN OUT N: the first N vertices of a binary PLY file of `float`
# properties (what `--dump-photons` writes), as a PLY file of its own (GNU dd).
first_vertices() {
  local in=$1 dst=$2 n=$3
  local header_len props
  header_len=$(grep -abo -m1 '^end_header$' "$in" | cut -d: -f1)
  # "end_header" and its newline
  header_len=$((header_len + 11))
  if ! head -c "$header_len" "$in" | grep -q '^format binary_little_endian'; then
    echo "photon_maps.sh: $in is not a binary little-endian PLY file" >&2
    return 1
  fi
  props=$(head -c "$header_len" "$in" | grep -c '^property float ')
  if [[ $props -ne $(head -c "$header_len" "$in" | grep -c '^property ') ]]; then
    echo "photon_maps.sh: $in has properties that are not float" >&2
    return 1
  fi
  {
    head -c "$header_len" "$in" | sed "s/^element vertex [0-9]*/element vertex $n/"
    dd if="$in" iflag=skip_bytes,count_bytes skip="$header_len" count="$((n * props * 4))" \
      bs=1M status=none
  } >"$dst"
}

# largest_of LOG FILE: the photon count of the largest map in FILE (the first ones), from
# the render's "wrote FILE (... the first N are the largest map, NAME)" line; 0 if none.
largest_of() {
  local log=$1 file=$2
  grep -F "wrote $file (" "$log" | sed -n 's/.*the first \([0-9]*\) are the largest map.*/\1/p' |
    head -n1 | grep . || echo 0
}

# map name from the same line
name_of() {
  grep -F "wrote $2 (" "$1" | sed -n 's/.*are the largest map, \(.*\))$/\1/p' | head -n1 || true
}

status=0
summary=()
# the shipped scenes' photons per pass before the automatic balance (issue 14)
declare -A scene_photons=([cornell_fog]=200000 [smoke]=200000 [room]=150000
                          [light_guide]=150000 [fire]=200000)
for scene in "${scenes[@]}"; do
  json=$root/scenes/$scene.json
  [[ -f $json ]] || { echo "photon_maps.sh: no scene $json" >&2; exit 1; }
  dump=$out/$scene.ply
  log=$out/$scene-render.log
  echo "== $scene: rendering $passes pass(es) with --dump-photons" >&2
  photons=(--photons "${PHOTONS:-${scene_photons[$scene]:-200000}}")
  if ! "$bin" render "$json" --integrator photon --passes "$passes" "${photons[@]}" \
      --resolution 64x48 --dump-photons "$dump" -o "$out/$scene.exr" 2>"$log"; then
    echo "photon_maps.sh: rendering $scene failed:" >&2
    cat "$log" >&2
    status=1
    continue
  fi
  # the largest volume map; the larger of the largest caustic and global maps
  picks=()
  vol=$out/$scene-volume.ply
  if [[ -f $vol ]]; then
    picks+=("volume:$vol:$(largest_of "$log" "$vol")")
  fi
  best_surface="" best_n=0
  for kind in caustic global; do
    f=$out/$scene-$kind.ply
    [[ -f $f ]] || continue
    n=$(largest_of "$log" "$f")
    if [[ $n -gt $best_n ]]; then best_surface=$f best_n=$n; fi
  done
  [[ -n $best_surface ]] && picks+=("surface:$best_surface:$best_n")
  if [[ ${REVERSE:-0} == 1 ]]; then
    rdump=$out/$scene-reverse.ply
    rlog=$out/$scene-reverse-render.log
    echo "== $scene: rendering 1 reverse pass with --dump-photons" >&2
    if "$bin" render "$json" --integrator reverse --passes 1 "${photons[@]}" \
        --dump-photons "$rdump" -o "$out/$scene-reverse.exr" 2>"$rlog"; then
      for kind in volume surface; do
        f=$out/$scene-reverse-$kind.ply
        [[ -f $f ]] && picks+=("reverse-$kind:$f:$(largest_of "$rlog" "$f")")
      done
    else
      echo "photon_maps.sh: the reverse render of $scene failed:" >&2
      cat "$rlog" >&2
      status=1
    fi
  fi
  for pick in "${picks[@]}"; do
    IFS=: read -r role file n <<<"$pick"
    if [[ $n -le 0 ]]; then
      echo "photon_maps.sh: $scene: no map size in the render log for $file" >&2
      status=1
      continue
    fi
    map=$out/$scene-$role-map.ply
    case $role in reverse-*) rl=$out/$scene-reverse-render.log ;; *) rl=$log ;; esac
    name=$(name_of "$rl" "$file")
    first_vertices "$file" "$map" "$n"
    echo "$scene $role map: $name, $n spheres -> $map" >&2
    [[ ${DUMP_ONLY:-0} == 1 ]] && continue
    table=$out/$scene-$role.txt
    cmd=("$bin" bench --spheres "$map" --index "$index" --threads "$threads"
      --queries "$queries" --rounds "$rounds" --verify --quiet --json "$out/$scene-$role.json")
    # shellcheck disable=SC2206
    cmd+=(${BENCH_ARGS:-})
    {
      echo "\$ ${cmd[*]#"$root/"}"
      echo "# $scene $role map $name ($n spheres); uptime: $(uptime)"
    } >"$table"
    if "${cmd[@]}" >>"$table"; then
      summary+=("$table")
    else
      echo "photon_maps.sh: bench on $map failed (see $table)" >&2
      status=1
    fi
    cat "$table"
    echo
  done
done
if [[ ${#summary[@]} -gt 0 ]]; then
  echo "tables: ${summary[*]}" >&2
fi
exit "$status"
