#!/usr/bin/env bash
# Checks that the C++ under core_cpp/ (include/, src/, python/: *.cpp, *.hpp, *.h) is laid out
# as .clang-format says, with the pinned clang-format (the `clang-format==X` wheel of
# pyproject.toml's `test` extra, installed into the venv by `make venv`). Prints each file that
# is not, with the start of the change clang-format would make, and exits 1 if there is any.
#   scripts/check_cpp_format.sh          check (`make cpp-format-check`, part of `make test`)
#   scripts/check_cpp_format.sh --fix    rewrite the files in place (`make format`)
# CLANG_FORMAT overrides the binary (default: .venv/bin/clang-format in the repository).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

fix=0
case "${1:-}" in
  "") ;;
  --fix) fix=1 ;;
  *) echo "usage: $0 [--fix]" >&2; exit 2 ;;
esac

cf="${CLANG_FORMAT:-$root/.venv/bin/clang-format}"
if [[ ! -x "$cf" ]]; then
  echo "check_cpp_format: $cf not found; 'make venv' installs the pinned clang-format" >&2
  exit 2
fi
want="$(grep -o '"clang-format==[^"]*"' pyproject.toml | head -n1 | sed 's/.*==\(.*\)"/\1/')"
have="$("$cf" --version | sed -n 's/.*clang-format version \([0-9][0-9.]*\).*/\1/p')"
if [[ -z "$want" || "$have" != "$want" ]]; then
  echo "check_cpp_format: $cf is version '${have:-?}', pyproject.toml pins '${want:-?}'" \
       "(other versions format some lines differently)" >&2
  exit 2
fi

mapfile -t files < <(find core_cpp/include core_cpp/src core_cpp/python -type f \
                       \( -name '*.cpp' -o -name '*.hpp' -o -name '*.h' \) | LC_ALL=C sort)
if (( ${#files[@]} == 0 )); then
  echo "check_cpp_format: no C++ files under core_cpp/" >&2
  exit 2
fi

if (( fix )); then
  "$cf" -i "${files[@]}"
  echo "check_cpp_format: formatted ${#files[@]} files with clang-format $have"
  exit 0
fi

bad=()
for f in "${files[@]}"; do
  if ! out="$("$cf" --dry-run --Werror "$f" 2>&1)"; then
    bad+=("$f")
    echo "not formatted: $f"
    if ! grep -q 'clang-format-violations' <<< "$out"; then  # not a layout difference: say what
      head -n 5 <<< "$out"
      continue
    fi
    diff -u --label "$f" --label "$f (clang-format)" "$f" <("$cf" "$f") | head -n 30 || true
  fi
done

if (( ${#bad[@]} )); then
  echo "check_cpp_format: ${#bad[@]} of ${#files[@]} files not formatted (clang-format $have):" \
       "run 'make format'" >&2
  exit 1
fi
echo "check_cpp_format: all ${#files[@]} C++ files formatted (clang-format $have)"
