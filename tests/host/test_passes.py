"""Declared passes (clrestir/passes.py): a declaration that does not match its kernel's
arguments is refused when the program is built, and a launch binds buffers by name.

Each negative control below is a declaration or a launch with one plausible mistake
(two arguments swapped, a written buffer declared read-only and the reverse, a buffer
missing, a misspelt name); every one must be rejected."""

import dataclasses

import pytest

from clrestir import passes, program
from clrestir.errors import ClrestirError, KernelBuildError

FEATURES = {"CLR_BSDF_KINDS": 3, "CLR_LIGHT_KINDS": 7}  # every BSDF and light kind


@pytest.fixture(scope="module")
def prog(device):
    return program.build(device, [p.file for p in passes.DI_PASSES], FEATURES)


@pytest.mark.parametrize("p", passes.DI_PASSES, ids=lambda p: p.kernel)
def test_pass_declaration_matches_its_kernel(prog, p):
    names = p.signature(prog.kernel(p.kernel))
    assert set(names) <= set(p.args) and names[-2:] == passes.COMMON
    assert set(p.args) - set(names) <= p.optional  # only optional arguments may be absent


def test_texture_arguments_are_passed_only_where_the_kernel_has_them(device):
    textured = program.build(device, [passes.GBUFFER.file], {**FEATURES, "CLR_TEXTURES": 1})
    plain = program.build(device, [passes.GBUFFER.file], FEATURES)
    with_tex = passes.GBUFFER.signature(textured.kernel("gbuffer"))
    without = passes.GBUFFER.signature(plain.kernel("gbuffer"))
    assert set(passes.TEXTURES) <= set(with_tex) and not set(passes.TEXTURES) & set(without)


def test_swapped_arguments_are_refused(prog):
    args = list(passes.TEMPORAL.args)
    i, j = args.index("surfaces"), args.index("prev_surfaces")
    args[i], args[j] = args[j], args[i]
    wrong = dataclasses.replace(passes.TEMPORAL, args=tuple(args))
    with pytest.raises(KernelBuildError, match=r"passes/di/temporal\.cl: kernel temporal_reuse takes"):
        wrong.signature(prog.kernel("temporal_reuse"))


def test_written_and_read_only_arguments_must_match_const(prog):
    reads_out = dataclasses.replace(passes.SPATIAL, writes=frozenset({"errors"}))
    with pytest.raises(KernelBuildError, match="'out' is not const"):
        reads_out.signature(prog.kernel("spatial_reuse"))
    writes_lights = dataclasses.replace(passes.SPATIAL, writes=passes.SPATIAL.writes | {"lights"})
    with pytest.raises(KernelBuildError, match="'lights' is declared written but is const"):
        writes_lights.signature(prog.kernel("spatial_reuse"))


def test_launch_binds_by_name_and_refuses_missing_or_unknown_buffers(prog):
    p = passes.SPATIAL
    names = p.signature(prog.kernel(p.kernel))
    bufs = {n: object() for n in names}
    assert p.arguments(names, bufs) == [bufs[n] for n in names]
    with pytest.raises(ClrestirError, match="no buffer given for out"):
        p.arguments(names, {k: v for k, v in bufs.items() if k != "out"})
    with pytest.raises(ClrestirError, match="no argument named outt"):
        p.arguments(names, {**bufs, "outt": object()})


def test_parameter_arguments_must_have_their_structs_type(device):
    """An argument named after a parameter struct (layout.PARAMS) must have that struct's
    type. Control: the same kernel with the right type passes."""
    import pyopencl as cl

    from clrestir import layout

    def kernel(ctype):
        src = layout.c_header() + (f"__kernel void k(__global const {ctype}* spatial, __global uint* errors, "
                                   "__global const FrameParams* params) { errors[0] = params->seed; }\n")
        return cl.Program(device.context, src).build(options=program.options_for({})).k

    p = passes.Pass("spatial", "probe.cl", "k", ("spatial", *passes.COMMON), writes=frozenset({"errors"}))
    assert p.signature(kernel("SpatialParams")) == ("spatial", *passes.COMMON)
    with pytest.raises(KernelBuildError, match="'spatial' is a TemporalParams"):
        p.signature(kernel("TemporalParams"))
