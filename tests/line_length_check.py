#!/usr/bin/python3
"""The column limit of .clang-format (ColumnLimit) on the C and C++ sources.

Usage: line_length_check.py ROOT [FILE ...]
Without files, every C/C++ source under ROOT's engine/, server/, client/,
tests/ and bench/ (build folders left out). Prints each line over the limit
as FILE:LINE: N columns, and exits 1 if there is one; columns are counted in
characters, as clang-format counts them, tabs as clang-format's 2 columns
of the Google style.
"""
import os
import re
import sys

SUFFIXES = (".cpp", ".hpp", ".h", ".c", ".cc")
FOLDERS = ("engine", "server", "client", "tests", "bench")


def column_limit(root):
    with open(os.path.join(root, ".clang-format"), encoding="utf-8") as f:
        m = re.search(r"^ColumnLimit:\s*(\d+)", f.read(), re.M)
    if not m:
        sys.exit(f"{root}/.clang-format sets no ColumnLimit")
    return int(m.group(1))


def sources(root):
    for folder in FOLDERS:
        for top, dirs, files in os.walk(os.path.join(root, folder)):
            dirs[:] = sorted(d for d in dirs if not d.startswith(("build", ".")))
            for name in sorted(files):
                if name.endswith(SUFFIXES):
                    yield os.path.join(top, name)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    root = sys.argv[1]
    limit = column_limit(root)
    files = sys.argv[2:] or list(sources(root))
    over = 0
    for path in files:
        with open(path, encoding="utf-8") as f:
            for number, line in enumerate(f, 1):
                columns = len(line.rstrip("\n").expandtabs(2))
                if columns > limit:
                    print(f"{os.path.relpath(path, root)}:{number}: {columns} columns (limit {limit})")
                    over += 1
    print(f"{len(files)} files, {over} lines over {limit} columns")
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
