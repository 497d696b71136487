"""Build the native tire callback ahead of time: numba compiles the dispatcher of
:mod:`mjrace.vehicle._tire_jit` (the same Python source of
:func:`~mjrace.vehicle.dynamics.body_forces`), llvmlite turns the LLVM module into an object file
and the C compiler links it into a small shared library.

Run as ``python -m mjrace.vehicle._tire_aot OUT.so`` by :func:`mjrace.vehicle.native_tire.build`
in a subprocess, so that the process that races never imports numba or LLVM (about 115 MB of
resident memory); it only ``dlopen``s the library (a few hundred kB).

The library exports:

* ``void mjrace_tire_control(const mjModel*, mjData*)``: the ``mjcb_control`` callback;
* ``int64 mjrace_tire_head``: the address of the table head (``[entry count, table address]``,
  :class:`~mjrace.vehicle.native_tire.NativeTable`), set by the loader;
* ``void (*mjrace_tire_fallback)(const mjModel*, mjData*)``: called for a data not in the table
  (the Python fallback), set by the loader.

Compiled with numba's ``numpy`` error model (no Python exception machinery, so the library
needs nothing of numba's runtime): the only divisions of eq. 2 are by constants of the car and by
the speed where it exceeds ``v_kin_min > 0``, so no division by zero can happen where the Python
reference would raise. No fast-math and the generic CPU: the same operations in the same order
as CPython's ``math``, so the forces agree with the Python reference bit for bit
(tests/test_native_tire.py).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path
from types import FunctionType

import llvmlite.binding as llvm
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from mjrace.vehicle import _tire_jit
from mjrace.vehicle.dynamics import body_forces

HEAD_SYMBOL = "mjrace_tire_head"
FALLBACK_SYMBOL = "mjrace_tire_fallback"
CONTROL_SYMBOL = "mjrace_tire_control"


def _global(builder, name: str, ty):  # type: ignore[no-untyped-def]
    mod = builder.module
    gv = mod.globals.get(name)
    if gv is None:
        gv = ir.GlobalVariable(mod, ty, name=name)
        gv.linkage = "external"
    return gv


@intrinsic
def _head(typingctx):  # type: ignore[no-untyped-def]
    sig = types.int64()

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.load(_global(builder, HEAD_SYMBOL, ir.IntType(64)))

    return sig, codegen


@intrinsic
def _call_fallback(typingctx, m, d):  # type: ignore[no-untyped-def]
    sig = types.void(types.voidptr, types.voidptr)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
        fp = builder.load(_global(builder, FALLBACK_SYMBOL, fnty.as_pointer()))
        with builder.if_then(builder.icmp_unsigned("!=", fp, ir.Constant(fnty.as_pointer(), None))):
            builder.call(fp, list(args))
        return context.get_dummy_value()

    return sig, codegen


def _numpy_model_serve():  # type: ignore[no-untyped-def]
    """:func:`mjrace.vehicle._tire_jit._serve` and everything it calls, compiled again from the
    same Python with the ``numpy`` error model (no exception machinery)."""
    g = dict(vars(_tire_jit))

    def rebuild(name: str):  # type: ignore[no-untyped-def]
        f = getattr(_tire_jit, name).py_func
        return njit(error_model="numpy")(FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__))

    g["_forces_nb"] = njit(error_model="numpy")(body_forces)
    for name in ("_clamp_nb", "tire_kernel", "_dispatch_row", "_serve"):
        g[name] = rebuild(name)
    return g["_serve"]


def _dispatcher():  # type: ignore[no-untyped-def]
    serve, ptr_to_int = _numpy_model_serve(), _tire_jit._ptr_to_int

    @njit(types.void(types.voidptr, types.voidptr), error_model="numpy")
    def dispatch(m, d):  # type: ignore[no-untyped-def]
        if not serve(_head(), ptr_to_int(d)):
            _call_fallback(m, d)

    return dispatch


def _library_ir() -> str:
    """The LLVM IR of the dispatcher and everything it calls, with the exported entry point."""
    dispatch = _dispatcher()
    (cres,) = dispatch.overloads.values()
    text = cres.library.get_llvm_str()
    inner = cres.fndesc.mangled_name
    # numba declared the two globals; the library defines them (set by the loader)
    text = text.replace(f"@{HEAD_SYMBOL} = external local_unnamed_addr global i64",
                        f"@{HEAD_SYMBOL} = global i64 0")  # fmt: skip
    text = text.replace(f"@{FALLBACK_SYMBOL} = external local_unnamed_addr global ptr",
                        f"@{FALLBACK_SYMBOL} = global ptr null")  # fmt: skip
    # The C entry point around numba's calling convention: i32 f(ret*, excinfo**, args...)
    text += f"""
define void @{CONTROL_SYMBOL}(ptr %m, ptr %d) {{
  %ret = alloca [16 x i8], align 8
  %exc = alloca ptr, align 8
  %st = call i32 @"{inner}"(ptr %ret, ptr %exc, ptr %m, ptr %d)
  ret void
}}
"""
    return text


def build(out: Path) -> None:
    """Compile and link the library to ``out`` (raises on any failure, with the reason)."""
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    mod = llvm.parse_assembly(_library_ir())
    mod.verify()
    # Only the entry point is exported: the Python-object wrappers numba made for every jitted
    # function (and what they need of numba's runtime and CPython) become internal and unused,
    # and the optimiser drops them.
    for fn in mod.functions:
        if not fn.is_declaration and fn.name != CONTROL_SYMBOL:
            fn.linkage = llvm.Linkage.internal
    target = llvm.Target.from_default_triple()
    # generic CPU, no fast-math: the same floating point as the Python reference
    tm = target.create_target_machine(cpu="", features="", opt=2, reloc="pic", codemodel="default")
    pb = llvm.create_pass_builder(tm, llvm.create_pipeline_tuning_options(speed_level=2))
    pb.getModulePassManager().run(mod, pb)
    for name in (HEAD_SYMBOL, FALLBACK_SYMBOL):
        if mod.get_global_variable(name).is_declaration:
            raise RuntimeError(f"the tire library does not define {name}")
    with tempfile.TemporaryDirectory() as tmp:
        obj = Path(tmp) / "tire.o"
        obj.write_bytes(tm.emit_object(mod))
        res = subprocess.run(["cc", "-shared", "-o", str(out), str(obj), "-lm"],
                             capture_output=True, text=True)  # fmt: skip
        if res.returncode != 0:
            raise RuntimeError(f"linking the tire library failed: {res.stderr.strip()}")
    undefined = subprocess.run(["nm", "-u", "-D", str(out)], capture_output=True, text=True)
    if undefined.returncode == 0:
        allowed = {"atan", "sin", "cos", "tan", "tanh", "sqrt", "fabs", "exp", "log", "pow",
                   "sincos", "__stack_chk_fail", "memset", "memcpy"}  # fmt: skip
        names = {ln.split()[-1].split("@")[0] for ln in undefined.stdout.splitlines() if ln.strip()}
        extra = sorted(n for n in names - allowed if not n.startswith(("_ITM", "__gmon", "__cxa", "_Jv")))
        if extra:
            raise RuntimeError(f"the tire library needs symbols it cannot have: {extra}")


if __name__ == "__main__":
    build(Path(sys.argv[1]))
