//! `fmi2SetDebugLogging`: switches the categories of [`crate::logger`].

use super::*;

/// `fmi2SetDebugLogging`.
///
/// # Safety
/// `categories` must point to `n` strings when `n > 0`.
pub unsafe fn set_debug_logging<M: Model>(
    c: fmi2Component,
    logging_on: fmi2Boolean,
    n: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    let f = Function::SetDebugLogging;
    unsafe {
        entry::<M>(c, f, |inst| {
            let cats = slice(categories, n, f, "categories")?;
            let mut names = Vec::with_capacity(n);
            for (i, &p) in cats.iter().enumerate() {
                match c_str(p) {
                    Some(s) => names.push(s),
                    None => {
                        return refused(format!(
                            "{}: categories[{i}] is null or not UTF-8",
                            f.c_name()
                        ))
                    }
                }
            }
            inst.logger
                .set_debug_logging(logging_on != 0, &names)
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))
        })
    }
}
