"""The machine code one control step runs: distinct instructions, 64-byte cache lines and 4 KiB
pages executed, read from a callgrind profile made with `--dump-instr=yes` (of the counted
region alone when `--toggle-collect` is used). `scripts/count-instructions` prints it beside
the instructions per step.

    python3 tools/code_footprint.py PROFILE [--by-function [N]]

Why it is counted: between two messages of a stream, the server's transport runs enough other
code to evict the step's lines from the core's own caches, so each message fetches the step's
code again from a farther cache. The instructions per step count the work of a warm step; the
lines count what a cold one has to fetch. `--by-function` lists the N functions (default 30)
with the most lines.
"""

import re
import sys
from collections import defaultdict

# A cost line starts with its instruction address: absolute (0x...), relative to the line
# before (+N / -N) or the same (*), then the source line, then the cost (Ir).
COST_LINE = re.compile(r"^(0x[0-9a-f]+|[+-]\d+|\*|\d+)\s+\S+\s+(\d+)")
NAMED = re.compile(r"^c?(?:fn|ob)=\((\d+)\)(?: (.*))?$")


def named(line, current_prefix, table, current):
    """Reads a (c)ob= or (c)fn= line, whose name callgrind gives once with its number and then
    the number alone: remembers the name, and returns the new current one if the line sets
    it (`current_prefix`), else `current`."""
    match = NAMED.match(line)
    if match and match.group(2):
        table[match.group(1)] = match.group(2)
    if not line.startswith(current_prefix):
        return current
    key = match.group(1) if match else line[len(current_prefix) :]
    return table.get(key, key)


def executed_by_function(path):
    """Addresses executed (cost above zero), as (object, address), per function name."""
    names = {}
    objects = {}
    executed = defaultdict(set)
    function = "?"
    # Addresses are within their object file (the binary, libc, libm): kept apart.
    current_object = "?"
    address = 0
    after_calls = False
    with open(path) as profile:
        for line in profile:
            line = line.rstrip("\n")
            if line.startswith(("ob=", "cob=")):
                current_object = named(line, "ob=", objects, current_object)
                continue
            if line.startswith(("fn=", "cfn=")):
                function = named(line, "fn=", names, function)
                continue
            if line.startswith("calls="):
                # The next cost line is the call's inclusive cost, at the call's address.
                after_calls = True
                continue
            cost = COST_LINE.match(line)
            if not cost:
                continue
            position = cost.group(1)
            if position.startswith("0x"):
                address = int(position, 16)
            elif position[0] in "+-":
                address += int(position)
            elif position != "*":
                address = int(position)
            if after_calls:
                after_calls = False
                continue
            if int(cost.group(2)) > 0:
                executed[function].add((current_object, address))
    return executed


def lines_of(addresses):
    return len({(obj, address >> 6) for obj, address in addresses})


def main():
    args = sys.argv[1:]
    if not args or args[0].startswith("-"):
        sys.exit(__doc__)
    executed = executed_by_function(args[0])
    everything = set().union(*executed.values()) if executed else set()
    pages = len({(obj, address >> 12) for obj, address in everything})
    lines = lines_of(everything)
    print(
        f"{len(everything)} instructions, {lines} lines of 64 B "
        f"({lines * 64 / 1024:.0f} KiB), {pages} pages of 4 KiB"
    )
    if "--by-function" in args:
        at = args.index("--by-function")
        count = int(args[at + 1]) if len(args) > at + 1 else 30
        rows = sorted(
            ((lines_of(a), len(a), name) for name, a in executed.items()), reverse=True
        )
        for function_lines, instructions, name in rows[:count]:
            print(f"{function_lines:6d} lines {instructions:6d} instructions  {name}")


if __name__ == "__main__":
    main()
