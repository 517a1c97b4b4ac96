"""Drop debug info and the static symbol table from ELF shared objects, as `strip --strip-debug` would.

    python strip_debug.py FILE.so ...    # rewrites each file in place; prints what it saved

The image build runs this on the installed extension modules (some wheels ship with DWARF, e.g.
uvloop: 12 MB of its 14 MB) because the slim base image has no binutils and the build must work
offline. Only sections the loader never maps are removed (``.debug_*``, ``.symtab``, ``.strtab``),
and only when they lie after every loadable segment, so the mapped bytes stay as they were; any
file that does not fit that layout (not 64-bit little-endian ELF, a kept section pointing to a
dropped one, ...) is left untouched.
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

__all__ = ["strip_debug"]

_EHDR = struct.Struct("<16sHHIQQQIHHHHHH")
_PHDR = struct.Struct("<IIQQQQQQ")
_SHDR = struct.Struct("<IIQQQQIIQQ")
_SHF_ALLOC = 0x2
_SHT_NOBITS = 8
_SHT_LINKS_INFO = {4, 9}  # SHT_RELA, SHT_REL: sh_info is a section index
_DROP = (".debug_", ".zdebug_")
_DROP_EXACT = {".symtab", ".strtab"}


def _align(n: int, a: int) -> int:
    return n if a <= 1 else (n + a - 1) // a * a


def strip_debug(path: Path) -> int:
    """Bytes saved (0 when the file is left as it was)."""
    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:  # ELFCLASS64, little-endian
        return 0
    _, _, _, _, _, phoff, shoff, _, _, phentsize, phnum, shentsize, shnum, shstrndx = _EHDR.unpack_from(data)
    if shoff == 0 or shentsize != _SHDR.size or phentsize != _PHDR.size:
        return 0
    phdrs = [_PHDR.unpack_from(data, phoff + i * phentsize) for i in range(phnum)]
    mapped_end = max([_EHDR.size, phoff + phnum * phentsize, *(p[2] + p[5] for p in phdrs)])
    shdrs = [list(_SHDR.unpack_from(data, shoff + i * shentsize)) for i in range(shnum)]
    strtab = shdrs[shstrndx]

    def name(sh: list[int]) -> str:
        start = strtab[4] + sh[0]
        return data[start : data.index(b"\0", start)].decode("ascii", "replace")

    drop = {i for i, sh in enumerate(shdrs) if name(sh).startswith(_DROP) or name(sh) in _DROP_EXACT}
    if not drop or shstrndx in drop:
        return 0
    for i, sh in enumerate(shdrs):
        if i in drop and (sh[2] & _SHF_ALLOC or sh[4] < mapped_end):
            return 0  # mapped, or inside the mapped part of the file: not ours to move
        if i not in drop and (sh[6] in drop or (sh[1] in _SHT_LINKS_INFO and sh[7] in drop)):
            return 0
    index = {old: new for new, old in enumerate(i for i in range(shnum) if i not in drop)}
    out = bytearray(data[:mapped_end])
    kept = []
    for i, sh in enumerate(shdrs):
        if i in drop:
            continue
        sh = sh.copy()
        if sh[4] >= mapped_end and sh[1] != _SHT_NOBITS and sh[5]:  # unmapped data: move it down
            body = data[sh[4] : sh[4] + sh[5]]
            out.extend(b"\0" * (_align(len(out), sh[8]) - len(out)))
            sh[4] = len(out)
            out.extend(body)
        elif sh[4] >= mapped_end:
            sh[4] = len(out)
        if sh[6]:
            sh[6] = index[sh[6]]
        if sh[1] in _SHT_LINKS_INFO and sh[7]:
            sh[7] = index[sh[7]]
        kept.append(sh)
    out.extend(b"\0" * (_align(len(out), 8) - len(out)))
    new_shoff = len(out)
    for sh in kept:
        out.extend(_SHDR.pack(*sh))
    header = list(_EHDR.unpack_from(data))
    header[6], header[12], header[13] = new_shoff, len(kept), index[shstrndx]
    out[: _EHDR.size] = _EHDR.pack(*header)
    if len(out) >= len(data):
        return 0
    tmp = path.with_name(path.name + ".strip")
    tmp.write_bytes(bytes(out))
    tmp.chmod(path.stat().st_mode)
    tmp.replace(path)
    return len(data) - len(out)


def main(argv: list[str]) -> int:
    total = 0
    for arg in argv:
        saved = strip_debug(Path(arg))
        total += saved
        if saved:
            print(f"{arg}: -{saved / 1e6:.1f} MB")
    print(f"strip_debug: {total / 1e6:.1f} MB saved in {len(argv)} files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
