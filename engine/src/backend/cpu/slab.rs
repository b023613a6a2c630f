//! Packed weights on huge pages: read-only arrays written once at load, laid out back to
//! back in 2 MiB-aligned slabs ([`HugeBuf`]) shared by every matrix of the process.
//!
//! Why: a decode step streams every weight panel from L3, and on 4 KiB pages the 6.8 MB of
//! a default model are ~1,700 TLB entries per pass; on 2 MiB pages they are four, and the
//! measured decode steps are faster for it (git log has the side-by-side figures). Packing each matrix into a huge buffer of its own would round every matrix up to 2 MiB of
//! memory, so small matrices share slabs instead.
//!
//! A slab lives as long as any matrix placed in it ([`Arc`]); the open slab that takes the
//! next matrix is held by the arena, so at most one partly used slab outlives the models
//! whose matrices it holds.
#![allow(unsafe_code)]

use std::fmt;
use std::ops::Deref;
use std::sync::{Arc, Mutex, PoisonError};

use super::huge::{HugeBuf, HUGE};

/// Bytes of a fresh slab (a default addition model's weights fill about one and a half).
const SLAB: usize = 8 << 20;
/// Offset alignment of each array within its slab: a page, so that every matrix starts a
/// fresh run for the hardware prefetcher.
const ALIGN: usize = 4096;

/// One slab: a huge-page buffer whose bytes `[0, used)` hold arrays already handed out.
struct Slab {
    /// Written only through `base`, only past `used`, under the arena lock.
    _buf: HugeBuf<u8>,
    base: *mut u8,
    cap: usize,
}

// SAFETY: the bytes behind `base` are written only under the arena lock, and only in the
// range past every array handed out; handed-out ranges are never written again, so
// sharing the slab across threads shares only immutable data.
unsafe impl Send for Slab {}
// SAFETY: as above.
unsafe impl Sync for Slab {}

/// The open slab and its fill level.
static ARENA: Mutex<Option<(Arc<Slab>, usize)>> = Mutex::new(None);

/// A read-only `[T]` copied into a huge-page slab.
pub struct Packed<T> {
    slab: Arc<Slab>,
    ptr: *const T,
    len: usize,
}

// SAFETY: the array is immutable after `new` and owned (through the `Arc`) by the slab.
unsafe impl<T: Sync> Send for Packed<T> {}
// SAFETY: as above.
unsafe impl<T: Sync> Sync for Packed<T> {}

impl<T: Copy> Packed<T> {
    /// Copies `data` into the open slab (a new one when it does not fit).
    pub fn new(data: &[T]) -> Self {
        assert!(std::mem::align_of::<T>() <= ALIGN);
        let bytes = std::mem::size_of_val(data);
        let mut arena = ARENA.lock().unwrap_or_else(PoisonError::into_inner);
        let fits = arena
            .as_ref()
            .is_some_and(|(s, used)| used.next_multiple_of(ALIGN) + bytes <= s.cap);
        if !fits {
            let cap = SLAB.max(bytes.next_multiple_of(HUGE));
            let mut buf = HugeBuf::<u8>::zeroed(cap);
            let base = buf.as_mut_ptr();
            *arena = Some((
                Arc::new(Slab {
                    _buf: buf,
                    base,
                    cap,
                }),
                0,
            ));
        }
        let (slab, used) = arena.as_mut().expect("an open slab exists");
        let off = used.next_multiple_of(ALIGN);
        *used = off + bytes;
        // SAFETY: `off + bytes <= cap` (checked above), so the destination lies inside the
        // slab's buffer, past every range handed out before (none of which is written
        // again); the source is a distinct live slice. The buffer is 2 MiB-aligned (a
        // `HugeBuf` of at least 2 MiB) and `off` a multiple of ALIGN >= the alignment of
        // `T`, so the array is aligned.
        let ptr = unsafe {
            let dst = slab.base.add(off);
            std::ptr::copy_nonoverlapping(data.as_ptr().cast::<u8>(), dst, bytes);
            dst.cast::<T>().cast_const()
        };
        debug_assert!(ptr.is_aligned());
        Self {
            slab: Arc::clone(slab),
            ptr,
            len: data.len(),
        }
    }
}

impl<T> Deref for Packed<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `ptr` points to `len` initialised, aligned `T`s inside the slab, which
        // `self.slab` keeps alive, and nothing writes them after `new`.
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }
}

impl<T: Copy> Clone for Packed<T> {
    fn clone(&self) -> Self {
        Self {
            slab: Arc::clone(&self.slab),
            ptr: self.ptr,
            len: self.len,
        }
    }
}

impl<T: PartialEq> PartialEq for Packed<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<T> fmt::Debug for Packed<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Packed({} values)", self.len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_keep_their_values_alignment_and_slabs() {
        let small: Vec<Packed<u16>> = (0..50u16)
            .map(|i| Packed::new(&vec![i; 1000 + usize::from(i)]))
            .collect();
        let big = Packed::new(&vec![7.5f32; (3 << 20) + 3]);
        let empty = Packed::<f32>::new(&[]);
        for (i, p) in small.iter().enumerate() {
            assert_eq!(p.len(), 1000 + i);
            assert!(p.iter().all(|&v| usize::from(v) == i));
            assert_eq!(p.as_ptr() as usize % ALIGN, 0);
        }
        assert_eq!(big.len(), (3 << 20) + 3);
        assert!(big.iter().all(|&v| v == 7.5));
        assert_eq!(big.as_ptr() as usize % ALIGN, 0);
        assert!(empty.is_empty());
        // Small arrays share slabs: 50 of them need far fewer than 50 (other tests may
        // open slabs in between, so not necessarily one).
        let mut slabs: Vec<*const Slab> = small.iter().map(|p| Arc::as_ptr(&p.slab)).collect();
        slabs.sort();
        slabs.dedup();
        assert!(slabs.len() < 25, "{} slabs", slabs.len());
        let c = small[3].clone();
        drop(small);
        assert!(c.iter().all(|&v| v == 3));
    }
}
