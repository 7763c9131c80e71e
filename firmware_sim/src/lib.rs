//! # trackletmapper-firmware — the map-coprocessor firmware
//!
//! One `no_std` firmware, built twice:
//!
//! * for the host (feature `std`): [`board`] runs [`Firmware`] behind a simulated UART on a
//!   TCP socket on 127.0.0.1, throttled to a baud rate, with seeded fault injection — fast
//!   tests and link experiments;
//! * for a Cortex-M4 (`cortex_m4/`, its own workspace): the same [`Firmware`] over the
//!   CMSDK UART of QEMU's `mps2-an386`.
//!
//! The layers: [`coproc::Coprocessor`] is the I/O-free state machine (bytes in, frames out;
//! map, costmap, planner, session, all in one `const`-constructible value for static
//! memory); [`Firmware`] is the loop that moves bytes between an
//! [`embedded_io`] UART and the state machine, with a status LED ([`OutputPin`]) and a
//! delay ([`DelayNs`]) for the power-on blink and error back-off.
//!
//! The host-native board lives here, behind `std`, rather than in the host crate, so that
//! the firmware's own tests and the `trackletmapper-board` binary run the board without
//! the host's heavy dependencies, and the host speaks to any board only through wire
//! frames over TCP (DESIGN.md §2: host and firmware share only the core's `wire`).
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[cfg(feature = "std")]
pub mod board;
pub mod coproc;

pub use coproc::{BusyClock, Coprocessor, DefaultCoprocessor};

use embedded_hal::delay::DelayNs;
use embedded_hal::digital::OutputPin;
use embedded_io::{Read, Write};

/// Bytes read from the UART per call.
pub const RX_CHUNK: usize = 64;

/// Why [`Firmware::step`] stopped.
#[derive(Debug, PartialEq, Eq)]
pub enum FirmwareError<E> {
    /// The UART failed.
    Uart(E),
    /// The UART reported end of stream (host-native board: the TCP peer closed).
    Closed,
}

/// The firmware loop over a UART `U`, a status LED `L` and a delay `D`.
pub struct Firmware<
    's,
    U,
    L,
    D,
    const W: usize,
    const H: usize,
    const C: usize,
    const O: usize,
    const P: usize,
> {
    uart: U,
    led: L,
    delay: D,
    core: &'s mut Coprocessor<W, H, C, O, P>,
    rx: [u8; RX_CHUNK],
    led_on: bool,
}

impl<
        's,
        U,
        L,
        D,
        const W: usize,
        const H: usize,
        const C: usize,
        const O: usize,
        const P: usize,
    > Firmware<'s, U, L, D, W, H, C, O, P>
where
    U: Read + Write,
    L: OutputPin,
    D: DelayNs,
{
    pub fn new(uart: U, led: L, delay: D, core: &'s mut Coprocessor<W, H, C, O, P>) -> Self {
        Firmware {
            uart,
            led,
            delay,
            core,
            rx: [0; RX_CHUNK],
            led_on: false,
        }
    }

    /// The state machine (map, stats).
    pub fn coprocessor(&self) -> &Coprocessor<W, H, C, O, P> {
        self.core
    }

    /// Power-on blink: three short flashes (30 ms in all, shorter than a host's answer
    /// timeout).
    pub fn blink(&mut self) {
        for _ in 0..3 {
            let _ = self.led.set_high();
            self.delay.delay_ms(5);
            let _ = self.led.set_low();
            self.delay.delay_ms(5);
        }
    }

    /// Reads what the UART has (blocking until at least one byte), feeds it to the state
    /// machine and transmits every response. The LED toggles once per response.
    pub fn step(&mut self) -> Result<(), FirmwareError<U::Error>> {
        let n = self.uart.read(&mut self.rx).map_err(FirmwareError::Uart)?;
        if n == 0 {
            return Err(FirmwareError::Closed);
        }
        // Busy time: from the bytes' arrival to the last answer written (waiting for bytes
        // is not counted).
        let t0 = self.core.clock_now();
        let outcome = self.handle_received(n);
        self.core.add_busy_since(t0);
        outcome
    }

    fn handle_received(&mut self, n: usize) -> Result<(), FirmwareError<U::Error>> {
        for &b in self.rx.get(..n).unwrap_or(&[]) {
            if let Some(frame) = self.core.on_byte(b) {
                self.uart.write_all(frame).map_err(FirmwareError::Uart)?;
                self.uart.flush().map_err(FirmwareError::Uart)?;
                self.led_on = !self.led_on;
                let _ = if self.led_on {
                    self.led.set_high()
                } else {
                    self.led.set_low()
                };
            }
        }
        Ok(())
    }

    /// Runs until the UART closes (host-native) and returns why it stopped. On a UART
    /// error it backs off 1 ms and carries on, so a glitch never stops the firmware.
    pub fn run(&mut self) -> FirmwareError<U::Error> {
        loop {
            match self.step() {
                Ok(()) => {}
                Err(FirmwareError::Closed) => return FirmwareError::Closed,
                Err(FirmwareError::Uart(_)) => self.delay.delay_ms(1),
            }
        }
    }
}
