//! Surface classes and their train ids, colours and loss weights (DESIGN.md §3).
//!
//! Train ids are the channel order of every model's logits and the values of every label
//! image; 255 is "unknown / ignore", as in Cityscapes `labelTrainIds`.

/// Number of surface classes a model predicts (the logit channels).
pub const NUM_CLASSES: usize = 4;

/// The train id that marks an unknown / ignored pixel or cell.
pub const UNKNOWN_ID: u8 = 255;

/// A ground-surface class, by train id.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum SurfaceClass {
    Obstacle = 0,
    Road = 1,
    Pedestrian = 2,
    Crossing = 3,
}

impl SurfaceClass {
    /// All classes in train-id order.
    pub const ALL: [SurfaceClass; NUM_CLASSES] = [
        SurfaceClass::Obstacle,
        SurfaceClass::Road,
        SurfaceClass::Pedestrian,
        SurfaceClass::Crossing,
    ];

    /// The class of a train id, or `None` for unknown (255) and out-of-range ids.
    pub const fn from_train_id(id: u8) -> Option<SurfaceClass> {
        match id {
            0 => Some(SurfaceClass::Obstacle),
            1 => Some(SurfaceClass::Road),
            2 => Some(SurfaceClass::Pedestrian),
            3 => Some(SurfaceClass::Crossing),
            _ => None,
        }
    }

    pub const fn train_id(self) -> u8 {
        self as u8
    }

    pub const fn name(self) -> &'static str {
        match self {
            SurfaceClass::Obstacle => "obstacle",
            SurfaceClass::Road => "road",
            SurfaceClass::Pedestrian => "pedestrian",
            SurfaceClass::Crossing => "crossing",
        }
    }

    /// Display colour (RGB) for label images people look at.
    pub const fn colour(self) -> [u8; 3] {
        match self {
            SurfaceClass::Obstacle => [178, 73, 73],
            SurfaceClass::Road => [128, 148, 255],
            SurfaceClass::Pedestrian => [255, 226, 108],
            SurfaceClass::Crossing => [42, 255, 61],
        }
    }

    /// Per-pixel cross-entropy weight used in training (the paper's values).
    pub const fn loss_weight(self) -> f32 {
        match self {
            SurfaceClass::Obstacle => 0.2,
            SurfaceClass::Road => 1.0,
            SurfaceClass::Pedestrian => 1.0,
            SurfaceClass::Crossing => 5.0,
        }
    }
}

/// Display colour of a train id; unknown and invalid ids are black.
pub const fn train_id_colour(id: u8) -> [u8; 3] {
    match SurfaceClass::from_train_id(id) {
        Some(class) => class.colour(),
        None => [0, 0, 0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_ids_round_trip() {
        for class in SurfaceClass::ALL {
            assert_eq!(SurfaceClass::from_train_id(class.train_id()), Some(class));
        }
        assert_eq!(SurfaceClass::from_train_id(UNKNOWN_ID), None);
        assert_eq!(SurfaceClass::from_train_id(4), None);
        assert_eq!(train_id_colour(UNKNOWN_ID), [0, 0, 0]);
    }
}
