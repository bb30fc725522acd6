"""Floating-point operations and library calls left in an object file, per function.

Counts are of instructions in the disassembly (objdump), so every generator is measured the
same way, after the compiler: scalar and packed forms count once each, a fused multiply-add
counts as one multiply and one add (and once under ``fma``, so that add + mul - fma is the
number of instructions).  A function's count includes the local functions it calls or jumps to
(CasADi's static helpers; a wrapper the compiler ends by a tail jump); calls to anything outside
the object (sqrt's errno fallback, pow, sin, ...) are the libm calls left in it.  x86-64 only
(SSE/AVX mnemonics, ELF relocations).
"""

from __future__ import annotations

import re
import subprocess
from collections import Counter
from pathlib import Path

_SYMBOL = re.compile(r"^[0-9a-f]+ <([^>]+)>:$")
_CALL = re.compile(r"\bcall\w*\s+\S+\s+<([^>+]+)")
_TAIL_CALL = re.compile(r"\bjmp\w*\s+\S+\s+<([^>+]+)>")  # a jump to another symbol's start
_RELOC_CALL = re.compile(r"R_X86_64_PLT32\s+([A-Za-z_][\w.]*)")
_KINDS = (
    ("div", re.compile(r"^v?div[sp][sd]\b")),
    ("sqrt", re.compile(r"^v?sqrt[sp][sd]\b")),
    ("fma", re.compile(r"^vf(n?m(add|sub)|madd|msub)\w*[sp][sd]\b")),
    ("mul", re.compile(r"^v?mul[sp][sd]\b")),
    ("add", re.compile(r"^v?(add|sub)[sp][sd]\b")),
)


def disassemble(obj: Path) -> dict[str, list[str]]:
    """{symbol: [instruction lines, relocation lines]} of an object file's text."""
    text = subprocess.run(
        ["objdump", "-d", "-r", "--no-show-raw-insn", str(obj)], capture_output=True, text=True, check=True
    ).stdout
    out, cur = {}, None
    for line in text.splitlines():
        m = _SYMBOL.match(line.strip())
        if m:
            cur = m.group(1)
            out[cur] = []
        elif cur is not None and line.strip():
            out[cur].append(line)
    return out


def count(obj: Path, symbol: str) -> Counter:
    """Operation counts of ``symbol`` and the local functions it reaches."""
    dis = disassemble(obj)
    seen, todo, c = set(), [symbol], Counter()
    while todo:
        sym = todo.pop()
        if sym in seen or sym not in dis:
            continue
        seen.add(sym)
        for line in dis[sym]:
            reloc = _RELOC_CALL.search(line)
            if reloc:
                target = reloc.group(1)
                if target in dis:
                    todo.append(target)
                else:
                    c["libm"] += 1
                    c[f"call:{target}"] += 1
                continue
            parts = line.split("\t")
            if len(parts) < 2:
                continue
            insn = parts[-1].strip()
            call = _CALL.search(insn) or _TAIL_CALL.search(insn)
            if call and call.group(1) in dis:
                todo.append(call.group(1))
                continue
            mnemonic = insn.split()[0] if insn else ""
            for kind, rx in _KINDS:
                if rx.match(mnemonic):
                    if kind == "fma":
                        c["fma"] += 1
                        c["mul"] += 1
                        c["add"] += 1
                    else:
                        c[kind] += 1
                    break
    return c
