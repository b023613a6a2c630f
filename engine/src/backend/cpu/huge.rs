//! Large buffers on transparent huge pages where the kernel allows it (`madvise`
//! `MADV_HUGEPAGE`, through memmap2, on the 2 MiB-aligned part of an anonymous mapping,
//! before the first touch).
//!
//! A decode batch's KV caches are read from L3 every step, a 4 KiB tile per (head, 32
//! positions); on 2 MiB pages those reads walk far fewer TLB entries. An anonymous mapping is
//! zero-filled by the kernel and advised before anything touches it, so pages are faulted
//! in, huge, only where they are used. Where the kernel refuses (or THP is off, or the mapping
//! fails) the buffer is an ordinary one: only speed depends on it.

use std::fmt;
use std::ops::{Deref, DerefMut};

use bytemuck::Pod;
use memmap2::MmapMut;

/// Bytes of a huge page (x86-64 transparent huge pages).
pub(super) const HUGE: usize = 2 << 20;

/// A zero-initialised `[T]` of fixed length, 2 MiB-aligned and huge-page advised when it is
/// at least 2 MiB long.
pub struct HugeBuf<T> {
    store: Store<T>,
    len: usize,
}

enum Store<T> {
    Heap(Vec<T>),
    /// `len` values from byte `off` of the mapping (a multiple of [`HUGE`] from its start).
    Mapped {
        map: MmapMut,
        off: usize,
    },
}

impl<T: Pod> HugeBuf<T> {
    /// `len` zero values.
    pub fn zeroed(len: usize) -> Self {
        let bytes = len * std::mem::size_of::<T>();
        let store = if bytes < HUGE {
            Store::Heap(vec![T::zeroed(); len])
        } else {
            match Self::mapped(bytes) {
                Some(store) => store,
                None => Store::Heap(vec![T::zeroed(); len]),
            }
        };
        Self { store, len }
    }

    fn mapped(bytes: usize) -> Option<Store<T>> {
        let map = MmapMut::map_anon(bytes + HUGE).ok()?;
        let addr = map.as_ptr() as usize;
        let off = addr.next_multiple_of(HUGE) - addr;
        #[cfg(target_os = "linux")]
        {
            // Advice only: a kernel without THP leaves ordinary pages, which is fine.
            let _ = map.advise_range(memmap2::Advice::HugePage, off, bytes / HUGE * HUGE);
        }
        Some(Store::Mapped { map, off })
    }
}

impl<T: Pod> Clone for HugeBuf<T> {
    fn clone(&self) -> Self {
        let mut c = Self::zeroed(self.len);
        c.copy_from_slice(self);
        c
    }
}

impl<T: Pod> Deref for HugeBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        match &self.store {
            Store::Heap(v) => v,
            Store::Mapped { map, off } => {
                bytemuck::cast_slice(&map[*off..*off + self.len * std::mem::size_of::<T>()])
            }
        }
    }
}

impl<T: Pod> DerefMut for HugeBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        let n = self.len * std::mem::size_of::<T>();
        match &mut self.store {
            Store::Heap(v) => v,
            Store::Mapped { map, off } => bytemuck::cast_slice_mut(&mut map[*off..*off + n]),
        }
    }
}

impl<T> fmt::Debug for HugeBuf<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "HugeBuf({} values)", self.len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeroed_aligned_and_cloned() {
        for len in [0, 10, (3 << 20) + 5] {
            let mut b = HugeBuf::<f32>::zeroed(len);
            assert_eq!(b.len(), len);
            assert!(b.iter().all(|&x| x == 0.0));
            if len * 4 >= HUGE {
                assert_eq!(b.as_ptr() as usize % HUGE, 0);
            }
            if len > 0 {
                b[len - 1] = 3.0;
            }
            let c = b.clone();
            assert_eq!(&*c, &*b);
        }
    }
}
