//! Stack measurement by painting: fill unused stack memory with a pattern, run code, then find the lowest
//! word that no longer holds the pattern. Sound as long as no interrupt handler runs meanwhile (this
//! firmware enables none) and the measured code does not happen to write the pattern value itself at its
//! deepest point (it would then be under-reported by at most that word).

/// The pattern painted into unused stack.
const PAINT: u32 = 0xC5AC_CE55;

extern "C" {
    /// Initial stack pointer (top of RAM), from cortex-m-rt's linker script.
    static _stack_start: u32;
    /// End of the statics (start of the free RAM that cortex-m-rt leaves to a heap), from cortex-m-rt.
    static __sheap: u32;
}

/// The current stack pointer.
#[inline(always)]
pub fn sp() -> usize {
    let sp: usize;
    // SAFETY: reads a register, touches no memory.
    unsafe { core::arch::asm!("mov {}, sp", out(reg) sp, options(nomem, nostack, preserves_flags)) };
    sp
}

/// Address of the top of the stack (the initial stack pointer).
pub fn top() -> usize {
    core::ptr::addr_of!(_stack_start) as usize
}

/// Address of the end of the statics in RAM.
pub fn statics_end() -> usize {
    core::ptr::addr_of!(__sheap) as usize
}

/// Paints the word-aligned range `[lo, hi)`, which must be unused stack below the current stack pointer
/// (or free RAM between the statics and the stack).
#[inline(always)]
pub fn paint(lo: usize, hi: usize) {
    let mut a = (lo + 3) & !3;
    while a + 4 <= hi {
        // SAFETY: the caller passes memory that holds no live object (free stack/RAM, word aligned).
        unsafe { core::ptr::write_volatile(a as *mut u32, PAINT) };
        a += 4;
    }
}

/// The lowest address in `[lo, hi)` whose word was overwritten since `paint(lo, hi)`, or `hi` if none.
#[inline(always)]
pub fn lowest_touched(lo: usize, hi: usize) -> usize {
    let mut a = (lo + 3) & !3;
    while a + 4 <= hi {
        // SAFETY: as in `paint`; reading free memory.
        if unsafe { core::ptr::read_volatile(a as *const u32) } != PAINT {
            return a;
        }
        a += 4;
    }
    hi
}
