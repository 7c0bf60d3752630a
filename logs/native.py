"""The numba and LLVM internals the flight log's compiled kernels use, fenced here: raw pointers, atomics and
unaligned word copies. Everything else in logs/ is plain numba (`njit`, `carray`) and numpy.

These rest on numba's `intrinsic` extension API and llvmlite's IR builder, which change between releases:
pyproject.toml pins numba (and with it llvmlite) to the versions tested, and tests/logs/test_native.py checks
each intrinsic's behaviour, so an upgrade that breaks one fails there first.
"""

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

WORD = 8  # bytes copy_word moves at a time


def _pointer(element):
    """An intrinsic: the int64 address as a pointer to element, for carray (addresses of memory the caller
    keeps alive)."""
    @intrinsic
    def pointer(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(element)))
        return types.CPointer(element)(types.int64), codegen
    return pointer


float64_pointer, int64_pointer = _pointer(types.float64), _pointer(types.int64)


@intrinsic
def load_acquire(typingctx, address):
    """The int64 at address, read with acquire ordering (another process's count)."""
    def codegen(context, builder, signature, args):
        return builder.load_atomic(builder.inttoptr(args[0], ir.IntType(64).as_pointer()), "acquire", 8)
    return types.int64(types.int64), codegen


@intrinsic
def store_release(typingctx, address, value):
    """*address = value with release ordering: every store before it is visible to a process that sees it."""
    def codegen(context, builder, signature, args):
        builder.store_atomic(args[1], builder.inttoptr(args[0], ir.IntType(64).as_pointer()), "release", 8)
        return context.get_dummy_value()
    return types.void(types.int64, types.int64), codegen


@intrinsic
def copy_word(typingctx, destination, source):
    """Copy the WORD bytes at address source to address destination (neither aligned)."""
    def codegen(context, builder, signature, args):
        word = ir.IntType(8 * WORD).as_pointer()
        value = builder.load(builder.inttoptr(args[1], word), align=1)
        builder.store(value, builder.inttoptr(args[0], word), align=1)
        return context.get_dummy_value()
    return types.void(types.int64, types.int64), codegen


@intrinsic
def store_word(typingctx, destination, value):
    """Store the int64 value at address destination (not aligned; little-endian, as MCAP's integers)."""
    def codegen(context, builder, signature, args):
        builder.store(args[1], builder.inttoptr(args[0], ir.IntType(64).as_pointer()), align=1)
        return context.get_dummy_value()
    return types.void(types.int64, types.int64), codegen
