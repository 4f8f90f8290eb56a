"""The three per-step FMI calls (set inputs, doStep, get outputs) straight to the FMU's C
functions through ctypes, with every argument made once.

FMPy's wrappers build new ctypes arrays and lists on every call, which costs several times the
C call itself; the master's hot path uses these instead. Everything else (instantiate,
initialise, reset, Model Exchange) goes through FMPy.
"""

from __future__ import annotations

from ctypes import byref, c_bool, c_double, c_int, c_size_t, c_uint32, c_void_p
from functools import partial

WARNING = 1  # fmi2Warning = fmi3Warning: a warning is logged and the run goes on
DISCARD = 2  # fmi2Discard = fmi3Discard: the step was not done; a shorter one may be


class RawCalls:
    """Set inputs, doStep and get outputs through ctypes, with every argument made once.

    `dll[name]` is a new function object (FMPy keeps its own, with argtypes, on `dll.name`);
    without argtypes ctypes passes the prepared ctypes objects as they are, which is the
    cheapest call it has. Only the values in `in_values`, `now` and `step` change per step.
    """

    def __init__(self, fmu, is_fmi2: bool, cs: bool, in_vrs: list[int], out_vrs: list[int],
                 redo: bool = False) -> None:
        instance = c_void_p(fmu.component)
        self.n_in = len(in_vrs)
        # three slots even without a mass input: the FMU reads only the first n_in
        self.in_values = (c_double * 3)()
        self.out_values = (c_double * len(out_vrs))()
        in_refs = (c_uint32 * self.n_in)(*in_vrs)
        out_refs = (c_uint32 * len(out_vrs))(*out_vrs)
        n_in, n_out = c_size_t(self.n_in), c_size_t(len(out_vrs))
        self.now, self.step = c_double(), c_double()
        if is_fmi2:
            self.set_name, self.get_name, self.do_step_name = (
                "fmi2SetReal", "fmi2GetReal", "fmi2DoStep")
            set_args = (instance, in_refs, n_in, self.in_values)
            get_args = (instance, out_refs, n_out, self.out_values)
            # noSetFMUStatePriorToCurrentPoint = fmi2True, as FMPy's doStep passes it
            step_args = (instance, self.now, self.step, c_int(1))
        else:
            self.set_name, self.get_name, self.do_step_name = (
                "fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep")
            set_args = (instance, in_refs, n_in, self.in_values, n_in)
            get_args = (instance, out_refs, n_out, self.out_values, n_out)
            # the flags fmi3DoStep returns are not used, as with FMPy's doStep before
            self._flags = (c_bool(), c_bool(), c_bool(), c_double())
            step_args = (instance, self.now, self.step, c_bool(True),
                         *(byref(flag) for flag in self._flags))
        # partial: the bound arguments are passed from C, without a Python frame per call
        self.set_inputs = partial(c_function(fmu, self.set_name), *set_args)
        self.get_outputs = partial(c_function(fmu, self.get_name), *get_args)
        if cs:  # a Model Exchange-only FMU has no doStep
            self.do_step = partial(c_function(fmu, self.do_step_name), *step_args)
        # with redo: the state before each step is saved (the FMU reuses one state object),
        # so that a discarded step can be redone shorter from there
        self.save_state = self.restore_state = None
        if redo:
            self.state = c_void_p()
            self.save_name, self.restore_name, self.free_name = (
                ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate") if is_fmi2 else
                ("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState"))
            self.save_state = partial(c_function(fmu, self.save_name), instance,
                                      byref(self.state))
            self.restore_state = partial(c_function(fmu, self.restore_name), instance,
                                         self.state)
            self.free_state = partial(c_function(fmu, self.free_name), instance,
                                      byref(self.state))


def c_function(fmu, name: str):
    function = fmu.dll[name]
    function.restype = c_int  # every FMI function used here returns its status
    return function
