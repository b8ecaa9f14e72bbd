#!/usr/bin/env bash
# Adds a trivial control mode ("hold": keeps the present command) to a scratch worktree of HEAD,
# checks that the workspace builds and that the wire's drift checks pass, and lists the files the
# mode took outside tests: the list docs/ARCHITECTURE.md gives for a new mode. Fails when a file
# the mode needs is missing from the edits below (the build or a drift check fails) or when it
# took more than 4 files outside tests (issue #18's target).
# Usage: bash tests/touch_points/new_mode.sh   (a few minutes: it checks the whole workspace;
# the scratch worktree shares this checkout's target directory and is removed at the end)
set -euo pipefail
repo=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
tmp=$(mktemp -d)
trap 'git -C "$repo" worktree remove --force "$tmp/wt" >/dev/null 2>&1 || true; rm -rf "$tmp"' EXIT
git -C "$repo" worktree add -q --detach "$tmp/wt" HEAD
cd "$tmp/wt"
export CARGO_TARGET_DIR="$repo/target"

# The mode: its code and name in the vocabulary, its step and its bumpless start in the core.
python3 - <<'PY'
def insert_after(path, anchor, text):
    s = open(path).read()
    assert s.count(anchor) == 1, f"{path}: the anchor {anchor!r} moved"
    open(path, "w").write(s.replace(anchor, anchor + text))

insert_after("wire/src/vocab.rs", '        Rst = 4 => "rst",\n',
             '        /// Holds the present command.\n        Hold = 5 => "hold",\n')
insert_after("core/src/arm.rs", "            Mode::Rst => self.rst.output(r_um, y_um),\n",
             "            Mode::Hold => self.last_v,\n")
insert_after("core/src/arm.rs", "            Mode::Rst => self.rst.start_from(y_um, u),\n",
             "            Mode::Hold => {}\n")
# The Python module's type stubs, for editors (the module itself takes the mode from Rust).
insert_after("python/microgrip/__init__.pyi", "    RST = 4\n", "    HOLD = 5\n")
# The test that says which code is the first unknown one.
s = open("wire/tests/vocab.rs").read()
open("wire/tests/vocab.rs", "w").write(s.replace("Mode::from_code(5), None", "Mode::from_code(6), None"))
PY
# The generated contract.
cargo run -q -p microgrip-wire --example wire_doc > docs/wire.md

cargo check -q --workspace --all-targets
cargo test -q --release -p microgrip-wire
# The Python module built from the worktree, and its stubs checked against it.
python3 -m pip install -q --disable-pip-version-check --root-user-action=ignore \
    --no-build-isolation --no-deps --target "$tmp/py" ./python
(cd python/tests && PYTHONPATH="$tmp/py" python3 -m unittest -q test_stubs)

echo "a new mode took, outside tests:"
outside=$(git diff --name-only | grep -v -E '(^|/)tests/' || true)
echo "$outside" | sed 's/^/  /'
echo "and in tests:"
git diff --name-only | grep -E '(^|/)tests/' | sed 's/^/  /' || true
n=$(echo "$outside" | grep -c . || true)
echo "$n files outside tests"
[ "$n" -le 4 ] || { echo "more than 4 (issue #18's target)" >&2; exit 1; }
