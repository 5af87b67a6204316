//! The firmware's link to the host through Arm semihosting: console output, the command line QEMU passes
//! (`-semihosting-config ...,arg=...`), and the exit status that becomes QEMU's.

use cortex_m_semihosting::{debug, nr};

/// Prints one line on the host's standard output.
macro_rules! outln {
    ($($arg:tt)*) => { cortex_m_semihosting::hprintln!($($arg)*) };
}
pub(crate) use outln;

/// Ends the program: QEMU exits with status 0 when `ok`, 1 otherwise.
pub fn exit(ok: bool) -> ! {
    debug::exit(if ok { debug::EXIT_SUCCESS } else { debug::EXIT_FAILURE });
    // Only reached when no debugger/emulator handles semihosting.
    loop {
        cortex_m::asm::bkpt();
    }
}

/// Reads the semihosting command line into `buf` and returns it (empty when the host gives none).
pub fn command_line(buf: &mut [u8]) -> &str {
    // SYS_GET_CMDLINE takes {buffer address, buffer length} and writes the length used back.
    let mut block: [usize; 2] = [buf.as_mut_ptr() as usize, buf.len()];
    // SAFETY: the block describes a writable buffer that lives for the whole call; the host writes at
    // most `buf.len()` bytes into it and the used length into block[1].
    let status = unsafe { cortex_m_semihosting::syscall1(nr::GET_CMDLINE, block.as_mut_ptr() as usize) };
    if status != 0 {
        return "";
    }
    let len = block[1].min(buf.len());
    core::str::from_utf8(&buf[..len]).unwrap_or("")
}

/// Panics end the run as a failure, with the message on the host's standard error.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    cortex_m_semihosting::heprintln!("FAIL: panic: {}", info);
    exit(false)
}
