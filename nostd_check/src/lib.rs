//! A `#![no_std]` artifact with no global allocator that links the core. See Cargo.toml.
//! Each module of the core is referenced here so its code is really linked.
#![no_std]

use trackletmapper_core::classes::SurfaceClass;

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Keeps a use of every core module alive in the link.
#[no_mangle]
pub extern "C" fn trackletmapper_nostd_check(train_id: u8) -> u32 {
    let mut acc = 0u32;
    if let Some(class) = SurfaceClass::from_train_id(train_id) {
        acc = acc.wrapping_add(u32::from(class.colour()[0]));
    }
    acc
}
