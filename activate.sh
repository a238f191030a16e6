# Source this file (`source activate.sh`) for a shell where `ros2 run PKG EXE` works.
# It activates the virtual environment made by scripts/setup.sh and the colcon overlay.
_khepera_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
if [ ! -f "$_khepera_root/ros2_ws/install/setup.bash" ]; then
  echo "activate.sh: run 'bash scripts/setup.sh' first (no colcon install found)" >&2
  return 1 2>/dev/null || exit 1
fi
. "$_khepera_root/.venv/bin/activate"
# ament_index finds the venv's own ROS packages only with the venv in AMENT_PREFIX_PATH.
case ":${AMENT_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *)
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}";; esac
# colcon's setup.bash adds the overlay and its typesupport libraries (LD_LIBRARY_PATH).
_khepera_nounset=0; case $- in *u*) _khepera_nounset=1; set +u;; esac
. "$_khepera_root/ros2_ws/install/setup.bash"
[ "$_khepera_nounset" = 1 ] && set -u
# Keep DDS discovery on this machine unless the user says otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export KHEPERA_ROOT="$_khepera_root"
# Same numbers on every x86-64 machine with AVX2 (CMA-ES campaigns are chaotic: one ulp
# parts two runs). OpenBLAS picks its kernels by CPU (Haswell's here, SkylakeX's on
# AVX-512 machines), and they round dot products differently; numpy picks AVX-512 code for
# some functions. Both are pinned to what an AVX2 machine runs, unless already set.
if grep -qw avx2 /proc/cpuinfo 2>/dev/null && grep -qw fma /proc/cpuinfo 2>/dev/null; then
  export OPENBLAS_CORETYPE="${OPENBLAS_CORETYPE:-Haswell}"
  export NPY_DISABLE_CPU_FEATURES="${NPY_DISABLE_CPU_FEATURES-X86_V4 AVX512_ICL AVX512_SPR}"
fi
unset _khepera_root _khepera_nounset
