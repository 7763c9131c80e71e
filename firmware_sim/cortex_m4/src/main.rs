//! The map-coprocessor firmware on a Cortex-M4: QEMU `mps2-an386`, UART0 bridged to TCP.
//!
//! Everything interesting is the shared [`trackletmapper_firmware::Firmware`] loop and
//! [`trackletmapper_firmware::DefaultCoprocessor`] state (map, costmap, planner, session),
//! placed in static memory through cortex-m-rt's `#[entry]` `static mut` (safe: the macro
//! hands out the one `&'static mut`). This file only adds the board: a CMSDK APB UART
//! driver, the FPGA LED, a cycle-count delay, the painted-stack probe and the SysTick
//! busy clock. Those need
//! volatile MMIO and raw linker-symbol reads, the only `unsafe` in the project, confined to
//! [`board`].
#![no_std]
#![no_main]

use cortex_m as _; // critical-section implementation for the link
use cortex_m_rt::entry;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_firmware::{DefaultCoprocessor, Firmware};

mod board;

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    // The core and the loop have no panicking paths; should one ever trigger, halt with
    // the LED on (a watchdog would reset a real board).
    board::Led::new().force_on();
    loop {
        cortex_m::asm::wfi();
    }
}

#[entry]
fn main() -> ! {
    // Const-initialised in .data/.bss by the linker: never built on the stack.
    static mut CORE: DefaultCoprocessor = DefaultCoprocessor::new(CellCoord::new(0, 0));
    CORE.set_stack_probe(board::stack_usage);
    if let Some(clock) = board::start_busy_clock() {
        CORE.set_busy_clock(clock);
    }
    let uart = board::Uart0::take();
    let mut fw = Firmware::new(uart, board::Led::new(), board::CycleDelay, CORE);
    fw.blink(); // power-on
    loop {
        // `run` only returns when the UART reports end of stream, which real hardware
        // never does; start over if it ever did.
        let _ = fw.run();
    }
}
