//! The map-coprocessor firmware: one `no_std` loop, built for the host (a simulated board
//! behind a TCP "UART") and for a Cortex-M4 under QEMU (`cortex_m4/`).
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
