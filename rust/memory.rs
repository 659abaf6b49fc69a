//! Sizes checked against the machine's memory before anything of that size is allocated.

use crate::C64;
use crate::error::{Error, Result};

/// Refuses outputs of `values` complex numbers (the product of their extents, which may
/// overflow) that the machine cannot hold: beyond its physical memory, the allocation would
/// succeed on an overcommitting system and the process be killed when it wrote the pages.
pub(crate) fn check_output_size(extents: &[&[usize]]) -> Result<usize> {
    let mut total: usize = 0;
    for dims in extents {
        let count = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        total = match count.and_then(|c| total.checked_add(c)) {
            Some(t) => t,
            None => {
                return Err(Error::OutOfMemory {
                    gib: f64::INFINITY,
                    what: "any address space",
                });
            }
        };
    }
    let bytes = total as f64 * std::mem::size_of::<C64>() as f64;
    if let Some(memory) = physical_memory()
        && bytes > memory as f64
    {
        return Err(Error::OutOfMemory {
            gib: bytes / (1u64 << 30) as f64,
            what: "this machine's memory",
        });
    }
    Ok(total)
}

/// The machine's physical memory in bytes, where the system says.
fn physical_memory() -> Option<u64> {
    #[cfg(unix)]
    {
        // SAFETY: sysconf only reads system configuration.
        let (pages, size) = unsafe {
            (
                libc::sysconf(libc::_SC_PHYS_PAGES),
                libc::sysconf(libc::_SC_PAGESIZE),
            )
        };
        if pages > 0 && size > 0 {
            return Some(pages as u64 * size as u64);
        }
    }
    None
}
