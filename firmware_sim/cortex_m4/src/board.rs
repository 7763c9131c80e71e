//! mps2-an386 board support: CMSDK APB UART0, FPGA LED, delay, stack probe, busy clock.
//!
//! # Safety
//!
//! This module is the only place with `unsafe`: volatile reads and writes of the memory-
//! mapped UART and FPGA registers at their fixed addresses (they always exist on this
//! machine and have no Rust-visible aliasing: the `Uart0::take` singleton makes UART0 owned
//! once), and reads of the stack region between the linker symbols `_stack_end` and
//! `_stack_start` for the painted-stack scan (plain RAM inside the stack region).
#![allow(unsafe_code)]

use core::ptr::{read_volatile, write_volatile};
use core::sync::atomic::{AtomicBool, Ordering};

use embedded_hal::delay::DelayNs;
use embedded_hal::digital::{ErrorType as PinErrorType, OutputPin};
use embedded_io::{ErrorType, Read, Write};

/// CMSDK APB UART0 of mps2-an386 (the first `-serial` of QEMU).
const UART0_BASE: usize = 0x4000_4000;
const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const BAUDDIV: usize = 0x10;
const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;
const STATE_OVERRUN: u32 = 0b11 << 2;
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_RX_EN: u32 = 1 << 1;
/// 25 MHz APB clock / 921,600 baud (≥ 16 as the CMSDK UART requires). QEMU ignores it.
const BAUD_DIVISOR: u32 = 25_000_000 / 921_600;
/// mps2 FPGA IO: LED register.
const FPGAIO_LED: usize = 0x4002_8000;
/// Core clock of the an386 image (25 MHz).
const CORE_HZ: u64 = 25_000_000;

#[inline]
fn reg_read(addr: usize) -> u32 {
    // SAFETY: `addr` is one of the fixed MMIO registers above (see module docs).
    unsafe { read_volatile(addr as *const u32) }
}

#[inline]
fn reg_write(addr: usize, value: u32) {
    // SAFETY: as in `reg_read`.
    unsafe { write_volatile(addr as *mut u32, value) }
}

/// Blocking driver of UART0.
pub struct Uart0 {
    /// Receiver overruns seen (bytes lost in the UART before the loop read them).
    pub overruns: u32,
}

static UART0_TAKEN: AtomicBool = AtomicBool::new(false);

impl Uart0 {
    /// Initialises UART0 (once; a second call spins, as it would be a firmware bug).
    pub fn take() -> Self {
        if UART0_TAKEN.swap(true, Ordering::AcqRel) {
            loop {
                cortex_m::asm::wfi();
            }
        }
        reg_write(UART0_BASE + BAUDDIV, BAUD_DIVISOR);
        reg_write(UART0_BASE + CTRL, CTRL_TX_EN | CTRL_RX_EN);
        // One dummy read after enabling RX, or QEMU can hold the first byte for ~1 s.
        let _ = reg_read(UART0_BASE + DATA);
        reg_write(UART0_BASE + STATE, STATE_OVERRUN);
        Uart0 { overruns: 0 }
    }

    #[inline]
    fn try_read_byte(&mut self) -> Option<u8> {
        let state = reg_read(UART0_BASE + STATE);
        if state & STATE_OVERRUN != 0 {
            reg_write(UART0_BASE + STATE, state & STATE_OVERRUN);
            self.overruns = self.overruns.wrapping_add(1);
        }
        if state & STATE_RX_FULL != 0 {
            Some(reg_read(UART0_BASE + DATA) as u8)
        } else {
            None
        }
    }
}

/// The UART never fails (overruns are counted, and the protocol recovers from lost bytes).
#[derive(Debug)]
pub enum UartError {}

impl core::fmt::Display for UartError {
    fn fmt(&self, _f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {}
    }
}

impl core::error::Error for UartError {}

impl embedded_io::Error for UartError {
    fn kind(&self) -> embedded_io::ErrorKind {
        match *self {}
    }
}

impl ErrorType for Uart0 {
    type Error = UartError;
}

impl Read for Uart0 {
    /// Blocks until one byte arrives, then takes whatever else is already there.
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, UartError> {
        if buf.is_empty() {
            return Ok(0);
        }
        let mut n = 0;
        for slot in buf.iter_mut() {
            let byte = if n == 0 {
                loop {
                    if let Some(b) = self.try_read_byte() {
                        break b;
                    }
                }
            } else {
                match self.try_read_byte() {
                    Some(b) => b,
                    None => break,
                }
            };
            *slot = byte;
            n += 1;
        }
        Ok(n)
    }
}

impl Write for Uart0 {
    fn write(&mut self, buf: &[u8]) -> Result<usize, UartError> {
        for &b in buf {
            while reg_read(UART0_BASE + STATE) & STATE_TX_FULL != 0 {}
            reg_write(UART0_BASE + DATA, u32::from(b));
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), UartError> {
        while reg_read(UART0_BASE + STATE) & STATE_TX_FULL != 0 {}
        Ok(())
    }
}

/// LED 0 of the FPGA IO block.
pub struct Led;

impl Led {
    pub fn new() -> Self {
        Led
    }

    pub fn force_on(&mut self) {
        reg_write(FPGAIO_LED, 1);
    }
}

impl PinErrorType for Led {
    type Error = core::convert::Infallible;
}

impl OutputPin for Led {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        reg_write(FPGAIO_LED, 0);
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Self::Error> {
        reg_write(FPGAIO_LED, 1);
        Ok(())
    }
}

/// Busy-wait delay counted in core cycles (25 MHz).
pub struct CycleDelay;

impl DelayNs for CycleDelay {
    fn delay_ns(&mut self, ns: u32) {
        let cycles = (u64::from(ns) * CORE_HZ / 1_000_000_000).max(1);
        cortex_m::asm::delay(u32::try_from(cycles).unwrap_or(u32::MAX));
    }
}

extern "C" {
    static _stack_start: u32;
    static _stack_end: u32;
}

/// Peak stack use: cortex-m-rt's `paint-stack` filled `_stack_end .. _stack_start` with
/// `0xCCCC_CCCC` before `main`; the lowest word that no longer holds the paint marks the
/// deepest the stack has been. Returns `(bytes used, stack size)`.
pub fn stack_usage() -> (u32, u32) {
    let top = core::ptr::addr_of!(_stack_start) as usize;
    let bottom = core::ptr::addr_of!(_stack_end) as usize;
    let mut p = bottom;
    while p < top {
        // SAFETY: p is a word-aligned address inside the stack region (module docs).
        let w = unsafe { read_volatile(p as *const u32) };
        if w != cortex_m_rt::STACK_PAINT_VALUE {
            break;
        }
        p += 4;
    }
    ((top - p) as u32, (top - bottom) as u32)
}

/// SysTick as a free-running 24-bit up-counter at the core clock, for the busy time the
/// firmware reports. Under QEMU with `-icount shift=0` one instruction is one nanosecond
/// of virtual time, so a tick is `1e9 / CORE_HZ` = 40 instructions: the host turns busy
/// ticks into instructions (`docs/BENCHMARKS.md`, "Onboard replay").
pub fn start_busy_clock() -> Option<trackletmapper_firmware::BusyClock> {
    let mut p = cortex_m::Peripherals::take()?;
    p.SYST
        .set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    p.SYST.set_reload(SYSTICK_MASK);
    p.SYST.clear_current();
    p.SYST.enable_counter();
    Some(trackletmapper_firmware::BusyClock {
        now: systick_up,
        mask: SYSTICK_MASK,
        hz: CORE_HZ as u32,
    })
}

const SYSTICK_MASK: u32 = 0x00FF_FFFF;

fn systick_up() -> u32 {
    SYSTICK_MASK - (cortex_m::peripheral::SYST::get_current() & SYSTICK_MASK)
}
