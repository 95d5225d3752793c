"""Every shared struct has the same size and field offsets on the device as in numpy."""

import numpy as np
import pyopencl as cl
import pytest

from clrestir import layout, program


def _probe(device):
    body, expected = [], []
    i = 0
    for s in layout.STRUCTS:
        body.append(f"out[{i}] = (uint)sizeof({s.name});")
        expected.append(s.dtype.itemsize)
        i += 1
        for name in s.dtype.names:
            body.append(f"out[{i}] = CLR_OFFSETOF({s.name}, {name});")
            expected.append(s.dtype.fields[name][1])
            i += 1
    # OpenCL C has no offsetof(); the classic null-pointer form is what the device
    # compiler lays out, which is exactly what we want to observe.
    src = layout.c_header() + "#define CLR_OFFSETOF(T, f) ((uint)(size_t)&(((T*)0)->f))\n" + (
        "__kernel void layout_probe(__global uint* out) {\n" + "\n".join(body) + "\n}\n"
    )
    prog = cl.Program(device.context, src).build(options=program.options_for({}))
    out = np.zeros(i, np.uint32)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    prog.layout_probe(device.queue, (1,), None, buf)
    cl.enqueue_copy(device.queue, out, buf)
    return out, np.array(expected, np.uint32)


def test_layout_matches_device(device):
    got, expected = _probe(device)
    assert got.tolist() == expected.tolist()


def test_layout_rejects_misaligned_struct():
    bad = layout.Struct("Bad", "misaligned", (layout.Field("a", "float", ""), layout.Field("b", "float4", "")))
    try:
        bad.dtype
    except ValueError as err:
        assert "misaligned" in str(err)
    else:
        raise AssertionError("a float4 at offset 4 must be rejected")


def test_layout_docs_never_nest_c_comments():
    """Every struct and field doc becomes a C block comment in clr_layout.h: a "/*" inside
    one made every build of every program warn ("'/*' within block comment"), and a "*/"
    would end the comment and break the build."""
    header = layout.c_header()
    for line in header.splitlines():  # a second opener on a line is inside a comment
        assert line.count("/*") <= 1, f"nested comment opener in clr_layout.h: {line!r}"
    for text in ("see passes/pt/*.cl", "ends early */ here"):  # control: both are refused
        bad = layout.Struct("Bad", text, (layout.Field("a", "float", ""),))
        with pytest.raises(ValueError, match="Bad"):
            bad.c_declaration()
        bad = layout.Struct("Bad", "", (layout.Field("a", "float", text),))
        with pytest.raises(ValueError, match="Bad.a"):
            bad.c_declaration()


def test_reservoir_is_at_most_32_bytes():
    assert layout.RESERVOIR.dtype.itemsize <= 32
    assert all(layout.RESERVOIR.dtype.fields[n][0].base == np.float32 or n in ("light", "flags")
               for n in layout.RESERVOIR.dtype.names)


def test_generated_header_guards_every_struct_size(device):
    """clr_layout.h fails to compile on a driver whose sizeof of a struct differs from the
    host's. The guard is checked by building the header as generated (passes) and with
    one expected size off by 4 bytes (a driver laying the struct out differently: must
    fail, naming the struct)."""
    header = layout.c_header()
    for s in layout.STRUCTS:
        assert f"(sizeof({s.name}) == {s.dtype.itemsize})" in header
    kernel = "__kernel void k(__global uint* out) { out[0] = 1u; }\n"
    cl.Program(device.context, header + kernel).build(options=program.options_for({}))
    n = layout.RESERVOIR.dtype.itemsize
    wrong = header.replace(f"(sizeof(Reservoir) == {n})", f"(sizeof(Reservoir) == {n + 4})")
    assert wrong != header
    try:
        cl.Program(device.context, wrong + kernel).build(options=program.options_for({}))
    except cl.RuntimeError as e:
        assert "clr_sizeof_Reservoir_matches_layout_py" in str(e)
    else:
        raise AssertionError("a wrong struct size compiled")


def test_shared_constants_do_not_collide():
    """RNG stream ids are distinct (two stages with one id draw the same numbers, a
    correlation no statistical test of one stage sees), test flags and light-kind bits
    are distinct single bits. The controls are the collisions two branches once made
    (the pixel-filter and on-read streams both took 8; their test flags both took 8)."""
    def distinct(values):
        return len(set(values)) == len(values)

    def single_bits(values):
        return distinct(values) and all(v > 0 and v & (v - 1) == 0 for v in values)

    assert distinct(list(layout.RNG_STREAMS.values()))
    # rng_init_sub packs pass | (sub << 4): a stream id must fit in 4 bits
    assert all(0 < v < 16 for v in layout.RNG_STREAMS.values())
    flags = [v for k, v in layout.CONSTANTS.items() if k.startswith("CLR_TEST_")]
    assert single_bits(flags) and single_bits(list(layout.LIGHT_KIND_BITS.values()))
    assert not distinct([*layout.RNG_STREAMS.values(), layout.RNG_STREAMS["CLR_PASS_PIXEL"]])
    assert not single_bits([*flags, layout.CONSTANTS["CLR_TEST_SHARED_JITTER"]])
    assert not single_bits([3])
