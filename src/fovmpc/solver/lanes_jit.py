"""The compile options of the lanes' block kernels (:mod:`fovmpc.solver.lanes`, :mod:`fovmpc.solver.lanes_riccati`)."""

from __future__ import annotations

from numba.core.compiler import CompilerBase, DefaultPassBuilder

from . import kernels as kn

__all__ = ["BJIT"]


class _NoAliasCompiler(CompilerBase):
    """numba's nopython pipeline with its ``noalias`` flag set: the array arguments of a block kernel are marked
    as not overlapping, so LLVM vectorises their lane loops without run-time overlap checks (a check per
    loop costs about as much as the loop on L = 8 lanes). Their callers pass disjoint segments."""

    def define_pipelines(self):  # noqa: D102 (numba's hook)
        self.state.flags.noalias = True
        pm = DefaultPassBuilder.define_nopython_pipeline(self.state)
        pm.finalize()
        return [pm]


#: The block kernels' compile options: the kernels' own, with the arguments marked as not overlapping.
BJIT = dict(kn.JIT, pipeline_class=_NoAliasCompiler)
