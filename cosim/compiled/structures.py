"""The compiled loop's data: ``loop.c``'s structures in ctypes, and the slaves' bindings filled into them.

A :class:`Binder` turns what each slave offers (:mod:`railcosim.cosim.slaves.binding`) and the
coupling's buffers into :class:`SlaveC` records that point into the very arrays the Python loop
uses, and keeps every object they point into alive.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from ..coupling import Coupling
from ..errors import CompiledLoopError
from ..slaves.binding import FmuBinding, InProcessBinding, LinearSteps, SourceSteps

__all__ = ["SlaveC", "PlanC", "Binder", "pointer", "address", "DOUBLE_P", "INT64_P", "UINT_P", "KIND_FMU",
           "KIND_LINEAR", "KIND_SOURCE", "DONE", "FMU_FAILED", "GUARD", "NOT_FINITE", "FUNCTIONS"]

DOUBLE_P = ctypes.POINTER(ctypes.c_double)
INT64_P = ctypes.POINTER(ctypes.c_int64)
UINT_P = ctypes.POINTER(ctypes.c_uint)

#: ``SlaveC.kind``: an FMU, an in-process slave stepped by a product, an in-process source.
KIND_FMU, KIND_LINEAR, KIND_SOURCE = 0, 1, 2
#: railcosim_run_block's outcomes.
DONE, FMU_FAILED, GUARD, NOT_FINITE = 0, 1, 2, 3
#: The FMI functions by the index ``PlanC.failed_function`` gives.
FUNCTIONS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", "fmi2SetRealInputDerivatives")


class SlaveC(ctypes.Structure):
    """``SlaveC`` of loop.c, field for field."""

    _fields_ = [("kind", ctypes.c_int64), ("component", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p),
                ("do_step", ctypes.c_void_p), ("n_take", ctypes.c_int64), ("take", INT64_P),
                ("inputs", DOUBLE_P), ("in_refs", UINT_P * 3), ("in_size", ctypes.c_int64 * 3),
                ("held_level", ctypes.c_int64), ("set_derivatives", ctypes.c_void_p),
                ("derivative_refs", UINT_P * 2), ("derivative_orders", ctypes.POINTER(ctypes.c_int) * 2),
                ("derivative_values", DOUBLE_P * 2), ("n_derivatives", ctypes.c_int64), ("out_refs", UINT_P * 2),
                ("out_size", ctypes.c_int64 * 2),
                ("out_values", DOUBLE_P * 2), ("n_scatter", ctypes.c_int64 * 2), ("scatter", INT64_P * 2),
                ("n_plan", ctypes.c_int64), ("plan_signals", INT64_P), ("plan_sources", INT64_P),
                ("call_time", ctypes.c_double), ("calls", ctypes.c_int64),
                ("z", DOUBLE_P), ("z_next", DOUBLE_P), ("n_z", ctypes.c_int64), ("n_states", ctypes.c_int64),
                ("n_x", ctypes.c_int64), ("transition", DOUBLE_P), ("columns", INT64_P), ("stacked", DOUBLE_P),
                ("weights", DOUBLE_P), ("map_buffer", DOUBLE_P), ("products", DOUBLE_P),
                ("output_buffer", DOUBLE_P), ("n_out", ctypes.c_int64), ("n_products", ctypes.c_int64),
                ("y_out", DOUBLE_P), ("source_block", DOUBLE_P), ("tail", DOUBLE_P), ("n_tail", ctypes.c_int64)]


class PlanC(ctypes.Structure):
    """``PlanC`` of loop.c, field for field."""

    _fields_ = [("n_slaves", ctypes.c_int64), ("slaves", ctypes.POINTER(SlaveC)),
                ("gauss_seidel", ctypes.c_int64), ("sequence", INT64_P), ("order", ctypes.c_int64),
                ("n_signals", ctypes.c_int64), ("n_y", ctypes.c_int64), ("n_inputs", ctypes.c_int64),
                ("Y", DOUBLE_P), ("inputs", DOUBLE_P), ("coef", DOUBLE_P), ("offsets", DOUBLE_P),
                ("history", DOUBLE_P), ("history_times", DOUBLE_P), ("history_count", ctypes.c_int64),
                ("source_index", INT64_P), ("scale", DOUBLE_P), ("limit", ctypes.c_double),
                ("times", DOUBLE_P), ("recording", ctypes.POINTER(ctypes.c_uint8)), ("y_block", DOUBLE_P),
                ("inputs_block", DOUBLE_P), ("failed_slave", ctypes.c_int64), ("failed_function", ctypes.c_int64),
                ("failed_status", ctypes.c_int64), ("blas_ilp64", ctypes.c_int64), ("dgemv", ctypes.c_void_p),
                ("ddot", ctypes.c_void_p), ("stop", INT64_P), ("deadline", ctypes.c_double),
                ("progress", ctypes.c_int64)]



def pointer(array: np.ndarray, kind: Any) -> Any:
    """A ctypes pointer to a numpy array's data (the caller keeps the array alive)."""
    return array.ctypes.data_as(kind)


def address(value: Any) -> int:
    """The address of a ctypes function or array."""
    return ctypes.cast(value, ctypes.c_void_p).value


class Binder:
    """Fills :class:`SlaveC` records from the slaves' bindings and the coupling, keeping what they point into.

    Parameters
    ----------
    coupling : Coupling
        The run's coupling, whose arrays the records point into.
    check_gemv : callable(matrix, name)
        Raises :class:`~railcosim.cosim.errors.CompiledLoopError` where the loop's product by ``matrix``
        would differ from numpy's dot.
    """

    def __init__(self, coupling: Coupling, check_gemv: Any) -> None:
        self.coupling = coupling
        self.check_gemv = check_gemv
        self.keep: list[Any] = []  # every array and ctypes object the structures point into

    def array(self, array: np.ndarray, kind: Any) -> Any:
        """A pointer to a contiguous array, kept alive with the records."""
        if not array.flags.c_contiguous:
            raise ValueError("the compiled loop needs contiguous arrays")
        self.keep.append(array)
        return pointer(array, kind)

    def inputs(self, record: SlaveC, i: int, has_inputs: bool) -> None:
        """The gather of slave ``i``'s inputs from the coefficients into its part of the input array."""
        coupling = self.coupling
        take = np.ascontiguousarray(coupling.take_index[i], dtype=np.int64)
        record.n_take = take.size if has_inputs else 0
        record.take = self.array(take, INT64_P)
        start = int(coupling.input_offsets[i])
        record.inputs = ctypes.cast(coupling.inputs.ctypes.data + start * coupling.inputs.itemsize, DOUBLE_P)

    def plan(self, record: SlaveC, plan: Any) -> None:
        """Gauss-Seidel: the signals the slave produces that a later slave reads (``interpolate_produced``)."""
        if plan is not None:
            signals, sources = (np.ascontiguousarray(a, dtype=np.int64) for a in plan[:2])
            record.n_plan = signals.size
            record.plan_signals, record.plan_sources = self.array(signals, INT64_P), self.array(sources, INT64_P)

    def fmu(self, record: SlaveC, i: int, binding: FmuBinding, has_inputs: bool) -> None:
        """Fill ``record`` from an FMU slave's functions, batches and readers (as its per-step calls use them)."""
        record.kind = KIND_FMU
        record.component = binding.component
        record.set_real, record.get_real, record.do_step = (address(f) for f in
                                                            (binding.set_real, binding.get_real, binding.do_step))
        self.inputs(record, i, has_inputs)
        if binding.set_derivatives is not None:  # values, then derivatives
            values = binding.inputs[0]
            record.in_refs[0], record.in_size[0] = ctypes.cast(values.references, UINT_P), values.size
            record.set_derivatives = address(binding.set_derivatives)
            record.n_derivatives = values.size
            for k, batch in enumerate(binding.derivatives):
                record.derivative_refs[k] = ctypes.cast(batch.references, UINT_P)
                record.derivative_orders[k] = ctypes.cast(batch.orders, ctypes.POINTER(ctypes.c_int))
                record.derivative_values[k] = ctypes.cast(batch.values, DOUBLE_P)
        else:
            for level, batch in enumerate(binding.inputs):
                record.in_refs[level] = ctypes.cast(batch.references, UINT_P)
                record.in_size[level] = batch.size
        self.keep.append(binding)
        offset = int(self.coupling.output_offsets[i])
        for which, reader in enumerate(binding.readers):
            record.out_size[which] = reader.size
            if not reader.size:
                continue
            record.out_refs[which] = ctypes.cast(reader.references, UINT_P)
            record.out_values[which] = ctypes.cast(reader.values, DOUBLE_P)
            if reader.positions is not None:
                scatter = np.ascontiguousarray(reader.positions + offset, dtype=np.int64)
                record.n_scatter[which] = scatter.size
                record.scatter[which] = self.array(scatter, INT64_P)

    def in_process(self, record: SlaveC, i: int, binding: InProcessBinding, name: str, n_out: int,
                   has_inputs: bool, block_steps: int) -> np.ndarray | None:
        """Fill ``record`` from an in-process slave's description of its steps; returns a source's block of
        outputs per step (filled in Python before each block), ``None`` for a linear slave."""
        steps = binding.steps
        coupling = self.coupling
        self.inputs(record, i, has_inputs)
        record.n_out = n_out
        offset = int(coupling.output_offsets[i])
        record.y_out = ctypes.cast(coupling.Y.ctypes.data + offset * coupling.Y.itemsize, DOUBLE_P)
        record.output_buffer = self.array(steps.outputs, DOUBLE_P)
        if isinstance(steps, SourceSteps):  # its outputs after each step come from Python, per block
            record.kind = KIND_SOURCE
            block = np.zeros((block_steps, max(n_out, 1)))
            record.source_block = self.array(block, DOUBLE_P)
            return block
        if not isinstance(steps, LinearSteps):
            raise CompiledLoopError(f"in-process instance {name!r}: steps of kind {type(steps).__name__} are not "
                                    "compiled")
        record.kind = KIND_LINEAR
        record.z, record.z_next = self.array(steps.z, DOUBLE_P), self.array(steps.z_next, DOUBLE_P)
        record.n_z, record.n_states, record.n_x = steps.z.size, steps.n_states, steps.n_x
        record.columns = self.array(np.ascontiguousarray(steps.columns, dtype=np.int64), INT64_P)
        for matrix in (steps.stacked, steps.weights):
            self.check_gemv(matrix, name)
        record.stacked, record.weights = self.array(steps.stacked, DOUBLE_P), self.array(steps.weights, DOUBLE_P)
        record.map_buffer = self.array(steps.map_buffer, DOUBLE_P)
        record.products = self.array(steps.products, DOUBLE_P)
        record.n_products = steps.n_products
        if steps.tail is not None and steps.tail.shape[0]:  # outputs after the quadratic ones (QuadraticMap.tail)
            self.check_gemv(steps.tail, name)
            record.tail, record.n_tail = self.array(steps.tail, DOUBLE_P), steps.tail.shape[0]
        return None
