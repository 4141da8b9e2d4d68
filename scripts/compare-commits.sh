#!/usr/bin/env bash
# Builds two commits and compares what a user sees from each, byte for byte (cmp):
#   - every reflect variant the BASE build lists, on .npy and OpenEXR inputs (unit, non-unit, zero,
#     non-finite and hard-case rays), at several --chunk sizes (with tails), npy and EXR output, and
#     the error figures that reflect prints for them and for generated buffers (aos and soa);
#   - every scene of `bounce bench intersect` traced with the bench's camera rays and their mirror
#     rays, closest and any hit, occlusion flags and surface points (scripts/compare/dump_hits.cpp,
#     built against each build's libraries);
#   - `bounce intersect` on the shapes of every scenes/*.json with seeded random rays (n, 8);
#   - every scene of scenes/ and the built-in one rendered with --float --aov at two sizes, half
#     at one, with the --png preview of each;
#   - the numeric error lines of `bounce check --rays 100000` (the table rows, one per variant and
#     layout; the other lines name the device and explain the table).
# Inputs come from scripts/compare/make_inputs.py (seeded, python3 with numpy), written once.
# Scenes that read ../shared (chrome's environment map) render only where ../shared exists beside
# this checkout; elsewhere they are listed as skipped.
#
# usage: scripts/compare-commits.sh BASE [NEW]      (NEW defaults to HEAD)
# Prints one line a comparison (same NAME / DIFFERENT NAME) and a summary; exit 0 only when every
# comparison is the same, 1 when one differs, 2 when a build or the setup fails.
# Environment: JOBS (build jobs, default nproc), KEEP=1 keeps the temporary folder.
set -euo pipefail

usage() {
    echo "usage: $0 BASE [NEW]" >&2
    exit 2
}
if [ $# -lt 1 ] || [ $# -gt 2 ]; then usage; fi
repo=$(git rev-parse --show-toplevel)
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
base_rev=$(git -C "$repo" rev-parse --verify --quiet "$1^{commit}") || { echo "no commit $1" >&2; exit 2; }
new_rev=$(git -C "$repo" rev-parse --verify --quiet "${2:-HEAD}^{commit}") ||
    { echo "no commit ${2:-HEAD}" >&2; exit 2; }

python=
for p in python3 /usr/bin/python3; do
    if command -v "$p" >/dev/null && "$p" -c 'import numpy' 2>/dev/null; then python=$p; break; fi
done
[ -n "$python" ] || { echo "needs python3 with numpy" >&2; exit 2; }

tmp=$(mktemp -d "${TMPDIR:-/tmp}/compare-commits.XXXXXX")
cleanup() {
    for side in base new; do
        [ -d "$tmp/$side" ] && git -C "$repo" worktree remove --force "$tmp/$side" 2>/dev/null
    done
    git -C "$repo" worktree prune
    if [ "${KEEP:-0}" = 1 ]; then echo "kept $tmp"; else rm -rf "$tmp"; fi
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# The kernels are those embedded in each binary, on the same device for both builds. PoCL keys its
# cache by source and options, so the two builds share one.
unset BOUNCE_KERNEL_DIR BOUNCE_CL_OPTIONS
export POCL_CACHE_DIR="$tmp/pocl-cache"
export CCACHE_BASEDIR="$tmp"
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
jobs=${JOBS:-$(nproc)}
# Scenes find ../shared relative to their own folder: $tmp/SIDE/scenes/../../shared.
shared=$(cd "$repo/.." && pwd)/shared
[ -d "$shared" ] && ln -s "$shared" "$tmp/shared"

fail() {
    echo "compare-commits: $*" >&2
    exit 2
}

# build SIDE REV: a detached worktree, a Release build of the CLI and the probe against its libraries.
build() {
    local side=$1 rev=$2 src=$tmp/$1 b=$tmp/$1/build
    git -C "$repo" worktree add --quiet --detach "$src" "$rev"
    echo "building $side ($(git -C "$repo" log -1 --format='%h %s' "$rev"))"
    cmake -S "$src" -B "$b" -G "Unix Makefiles" -DCMAKE_BUILD_TYPE=Release -DBOUNCE_BUILD_TESTS=OFF \
        "${launcher[@]}" >"$tmp/$side.log" 2>&1 ||
        { tail -20 "$tmp/$side.log"; fail "cmake failed for $side"; }
    cmake --build "$b" -j"$jobs" --target bounce_cli >>"$tmp/$side.log" 2>&1 ||
        { tail -40 "$tmp/$side.log"; fail "build failed for $side"; }
    # The probe: compiled with bounce_cli's flags and linked as bounce_cli is, its objects replaced.
    local flags=$b/CMakeFiles/bounce_cli.dir/flags.make link=$b/CMakeFiles/bounce_cli.dir/link.txt
    local cxx defines includes cxxflags relink
    cxx=$(sed -n 's/^CMAKE_CXX_COMPILER:[A-Z]*=//p' "$b/CMakeCache.txt")
    defines=$(sed -n 's/^CXX_DEFINES = //p' "$flags")
    includes=$(sed -n 's/^CXX_INCLUDES = //p' "$flags")
    cxxflags=$(sed -n 's/^CXX_FLAGS = //p' "$flags")
    relink=$(sed -E -e 's# CMakeFiles/bounce_cli\.dir/[^ ]+\.o##g' \
        -e 's# -o bounce # -o dump_hits dump_hits.o #' "$link")
    # shellcheck disable=SC2086  # the flags are CMake's, one word each
    (cd "$b" && "$cxx" $defines $includes $cxxflags -c "$here/compare/dump_hits.cpp" -o dump_hits.o &&
        eval "$relink") \
        >>"$tmp/$side.log" 2>&1 || { tail -40 "$tmp/$side.log"; fail "probe build failed for $side"; }
}

build base "$base_rev"
build new "$new_rev"

echo "generating inputs"
"$python" "$here/compare/make_inputs.py" "$tmp/in" "$tmp/base/scenes" || fail "input generation failed"

same=0
different=0
skipped=0
say() {  # WORD NAME [why]
    printf '%-10s %s\n' "$1" "$2${3:+ ($3)}"
    case $1 in
        same) same=$((same + 1)) ;;
        skipped) skipped=$((skipped + 1)) ;;
        *) different=$((different + 1)) ;;
    esac
}

# [EXPECT=rc] [FILTER=function] run_case NAME CMD...: runs CMD once per build in $tmp/in, with
# @BUILD@ its build folder, @SRC@ its source tree and @OUT@ an empty folder for its outputs; then
# compares every file the two runs left in @OUT@, the exit code, and (FILTER set) the lines of
# stdout that FILTER keeps, and stderr where the exit code is not 0. BASE must exit with EXPECT
# (default 0), or the case is FAILED.
run_case() {
    local name=$1 side rc
    shift
    for side in base new; do
        local out=$tmp/out/$side/$name args
        mkdir -p "$out"
        args=("${@//@BUILD@/$tmp/$side/build}")
        args=("${args[@]//@SRC@/$tmp/$side}")
        args=("${args[@]//@OUT@/$out}")
        rc=0
        (cd "$tmp/in" && "${args[@]}") >"$tmp/out/$side.stdout" 2>"$tmp/out/$side.stderr" || rc=$?
        echo "$rc" >"$out/exit"
        [ "$rc" = 0 ] || cp "$tmp/out/$side.stderr" "$out/stderr"
        [ -z "${FILTER:-}" ] || "$FILTER" <"$tmp/out/$side.stdout" >"$out/stdout"
        # BASE's exit code is the case's premise; NEW's is compared with it below.
        if [ "$side" = base ] && [ "$rc" != "${EXPECT:-0}" ]; then
            say FAILED "$name" "base exited $rc: $(head -c 300 "$tmp/out/base.stderr" | tr '\n' ' ')"
            rm -rf "$tmp/out/base/$name"
            return
        fi
    done
    local f
    while read -r f; do
        if cmp -s "$tmp/out/base/$name/$f" "$tmp/out/new/$name/$f"; then
            say same "$name/$f"
        else
            say DIFFERENT "$name/$f"
        fi
    done < <( (cd "$tmp/out/base/$name" && find . -type f; cd "$tmp/out/new/$name" && find . -type f) |
        sed 's#^\./##' | sort -u)
    [ "${KEEP:-0}" = 1 ] || rm -rf "$tmp/out/base/$name" "$tmp/out/new/$name"
}

# The variants the BASE build lists (reflect --help: --variant TEXT:{f32,...}).
list_variants() {
    "$tmp/$1/build/bounce" reflect --help | sed -n 's/.*--variant TEXT:{\([^}]*\)}.*/\1/p' | tr ',' ' '
}
variants=$(list_variants base)
new_variants=$(list_variants new)
[ -n "$variants" ] || fail "cannot read the variants from bounce reflect --help"
if [ "$variants" = "$new_variants" ]; then say same "reflect/variants ($variants)"; else
    say DIFFERENT "reflect/variants" "base: $variants; new: $new_variants"
fi

# What reflect prints that is not a time: the non-finite count and the error against long double.
reflect_figures() { grep -E '^ *(non-finite rays|error against)' || true; }
# bounce check's table rows: one per variant and layout, the measured errors and the verdict.
check_rows() { awk -v vs=" $variants " 'index(vs, " " $1 " ") > 0' ; }

for v in $variants; do
    FILTER=reflect_figures run_case "reflect/$v/npy" \
        @BUILD@/bounce reflect --variant "$v" --dirs reflect/D.npy --normals reflect/N.npy -o @OUT@/R.npy \
        --error
    # One ray a chunk only on the first 20,000 rays (D20k.npy): a launch a ray is slow.
    run_case "reflect/$v/npy-chunk-1" @BUILD@/bounce reflect --variant "$v" --dirs reflect/D20k.npy \
        --normals reflect/N20k.npy -o @OUT@/R.npy --chunk 1
    for chunk in 1000 4099 65536; do
        run_case "reflect/$v/npy-chunk-$chunk" @BUILD@/bounce reflect --variant "$v" --dirs reflect/D.npy \
            --normals reflect/N.npy -o @OUT@/R.npy --chunk "$chunk"
    done
    FILTER=reflect_figures run_case "reflect/$v/exr-one-file" \
        @BUILD@/bounce reflect --variant "$v" --dirs reflect/DN.exr --normals reflect/DN.exr -o @OUT@/R.exr \
        --error
    run_case "reflect/$v/exr-two-files-half-out" \
        @BUILD@/bounce reflect --variant "$v" --dirs reflect/D.exr --normals reflect/N.exr -o @OUT@/R.exr \
        --half
    run_case "reflect/$v/exr-named-layers-chunk-4099" \
        @BUILD@/bounce reflect --variant "$v" --dirs reflect/dirnrm.exr --normals reflect/dirnrm.exr \
        --dir-layer dir --normal-layer nrm -o @OUT@/R.exr --chunk 4099
    for layout in aos soa; do
        expect=0
        # The octahedral variants have no soa layout: both builds must refuse it the same way.
        [ "$layout" = soa ] && case $v in oct32*) expect=3 ;; esac
        EXPECT=$expect FILTER=reflect_figures run_case "reflect/$v/generated-$layout" \
            @BUILD@/bounce reflect --variant "$v" --rays 300000 --seed 7 --layout "$layout"
    done
done

FILTER=check_rows run_case "check/rays-100000" @BUILD@/bounce check --rays 100000

FILTER="cat" run_case "bench-intersect/hits" @BUILD@/dump_hits @OUT@

for scene in "$tmp"/in/intersect/*.json; do
    s=$(basename "$scene" .json)
    run_case "intersect/$s/closest" @BUILD@/bounce intersect --scene "intersect/$s.json" \
        --rays "intersect/$s.rays.npy" -o @OUT@/H.npy
    run_case "intersect/$s/closest-chunk-1040" @BUILD@/bounce intersect --scene "intersect/$s.json" \
        --rays "intersect/$s.rays.npy" -o @OUT@/H.npy --chunk 1040
    run_case "intersect/$s/any" @BUILD@/bounce intersect --scene "intersect/$s.json" \
        --rays "intersect/$s.rays.npy" -o @OUT@/H.npy --any-hit
done

render_scenes=(builtin)
for scene in "$tmp"/base/scenes/*.json; do render_scenes+=("$(basename "$scene" .json)"); done
for s in "${render_scenes[@]}"; do
    arg=()
    if [ "$s" != builtin ]; then
        arg=("@SRC@/scenes/$s.json")
        if [ ! -f "$tmp/new/scenes/$s.json" ]; then say DIFFERENT "render/$s" "not in NEW"; continue; fi
        if grep -q '/shared/' "$tmp/base/scenes/$s.json" && [ ! -d "$shared" ]; then
            say skipped "render/$s" "needs $shared"
            continue
        fi
    fi
    for size in 333x77 640x360; do
        run_case "render/$s/float-aov-$size" @BUILD@/bounce render "${arg[@]}" --width "${size%x*}" \
            --height "${size#*x}" --spp 2 --float --aov -o @OUT@/render.exr --png @OUT@/render.png
    done
    run_case "render/$s/half-333x77" @BUILD@/bounce render "${arg[@]}" --width 333 --height 77 --spp 2 \
        -o @OUT@/render.exr --png @OUT@/render.png
done
for scene in "$tmp"/new/scenes/*.json; do
    s=$(basename "$scene" .json)
    [ -f "$tmp/base/scenes/$s.json" ] || say skipped "render/$s" "only in NEW"
done

short() { git -C "$repo" rev-parse --short "$1"; }
echo "compare-commits: base $(short "$base_rev"), new $(short "$new_rev"):" \
    "$((same + different)) comparisons, $same same, $different different, $skipped skipped"
[ "$different" = 0 ] && [ "$same" -gt 0 ]
