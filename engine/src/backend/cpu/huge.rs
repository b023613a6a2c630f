//! Large buffers on transparent huge pages where the kernel allows it (`madvise`
//! `MADV_HUGEPAGE` on the 2 MiB-aligned part, before the first touch).
//!
//! A decode batch's KV caches are read from L3 every step, a 4 KiB tile per (head, 32
//! positions); on 2 MiB pages those reads walk far fewer TLB entries. The allocation is zeroed
//! by the allocator (fresh pages) and advised before anything touches it, so pages are
//! faulted in, huge, only where they are used. Where the kernel refuses (or THP is off) the
//! buffer is an ordinary one: only speed depends on it.
#![allow(unsafe_code)]

use std::fmt;
use std::ops::{Deref, DerefMut};

/// Bytes of a huge page (x86-64 transparent huge pages).
pub(super) const HUGE: usize = 2 << 20;

/// A zero-initialised `[T]` of fixed length, 2 MiB-aligned and huge-page advised when it is
/// at least 2 MiB long.
pub struct HugeBuf<T> {
    buf: Vec<T>,
    off: usize,
    len: usize,
}

impl<T: Copy + Default> HugeBuf<T> {
    /// `len` default values.
    pub fn zeroed(len: usize) -> Self {
        let sz = std::mem::size_of::<T>().max(1);
        if len * sz < HUGE {
            return Self {
                buf: vec![T::default(); len],
                off: 0,
                len,
            };
        }
        let extra = HUGE / sz;
        // Zeroed by the allocator (fresh pages, untouched), then advised before first use.
        let buf = vec![T::default(); len + extra];
        let addr = buf.as_ptr() as usize;
        let off = (addr.next_multiple_of(HUGE) - addr) / sz;
        advise_huge(addr + off * sz, (len * sz) / HUGE * HUGE);
        Self { buf, off, len }
    }
}

impl<T: Copy + Default> Clone for HugeBuf<T> {
    fn clone(&self) -> Self {
        let mut c = Self::zeroed(self.len);
        c.copy_from_slice(self);
        c
    }
}

impl<T> Deref for HugeBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.buf[self.off..self.off + self.len]
    }
}

impl<T> DerefMut for HugeBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.buf[self.off..self.off + self.len]
    }
}

impl<T> fmt::Debug for HugeBuf<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "HugeBuf({} values)", self.len)
    }
}

#[cfg(all(target_os = "linux", target_arch = "x86_64"))]
fn advise_huge(addr: usize, len: usize) {
    const SYS_MADVISE: i64 = 28;
    const MADV_HUGEPAGE: i64 = 14;
    if len == 0 {
        return;
    }
    let _ret: i64;
    // SAFETY: madvise(MADV_HUGEPAGE) on a range of this process's own allocation only
    // changes how the kernel backs those pages (their contents stay zero, as untouched); it
    // reads and writes no user memory. `syscall` clobbers rcx and r11, declared below.
    unsafe {
        std::arch::asm!(
            "syscall",
            inlateout("rax") SYS_MADVISE => _ret,
            in("rdi") addr,
            in("rsi") len,
            in("rdx") MADV_HUGEPAGE,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack),
        );
    }
}

#[cfg(not(all(target_os = "linux", target_arch = "x86_64")))]
fn advise_huge(_addr: usize, _len: usize) {}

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
