//! The derivative functions these FMUs do not provide: `fmi2GetDirectionalDerivative`,
//! `fmi2SetRealInputDerivatives`, `fmi2GetRealOutputDerivatives` (refused with `fmi2Error`).

use super::*;

/// `fmi2GetDirectionalDerivative`: not supported (`providesDirectionalDerivative="false"`).
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn get_directional_derivative<M: Model>(
    c: fmi2Component,
    _unknown: *const fmi2ValueReference,
    _n_unknown: usize,
    _known: *const fmi2ValueReference,
    _n_known: usize,
    _dv_known: *const fmi2Real,
    _dv_unknown: *mut fmi2Real,
) -> fmi2Status {
    let f = Function::GetDirectionalDerivative;
    unsafe {
        entry::<M>(c, f, |_| {
            unsupported(f, "providesDirectionalDerivative=\"false\"")
        })
    }
}

/// `fmi2SetRealInputDerivatives`: not supported (`canInterpolateInputs="false"`).
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn set_real_input_derivatives<M: Model>(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *const fmi2Real,
) -> fmi2Status {
    let f = Function::SetRealInputDerivatives;
    unsafe { entry::<M>(c, f, |_| unsupported(f, "canInterpolateInputs=\"false\"")) }
}

/// `fmi2GetRealOutputDerivatives`: not supported (`maxOutputDerivativeOrder="0"`).
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn get_real_output_derivatives<M: Model>(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *mut fmi2Real,
) -> fmi2Status {
    let f = Function::GetRealOutputDerivatives;
    unsafe { entry::<M>(c, f, |_| unsupported(f, "maxOutputDerivativeOrder=\"0\"")) }
}
