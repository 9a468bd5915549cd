//! Robot-side protection zones over Kortex: conversion between [`ProtectionZone`] and the
//! `Base.ProtectionZone` message, and the Create / Delete / ReadAll calls.

use super::uid;
use super::{KortexDriver, classify};
use crate::error::DriverError;
use crate::pb::kinova::api::base::{
    self as kb, Point, ProtectionZoneHandle, ProtectionZoneList, RotationMatrix, RotationMatrixRow,
    ShapeType,
};
use crate::pb::kinova::api::common::Empty;
use crate::types::{ProtectionZone, ZoneShape};

fn narrow(v: f64) -> f32 {
    // Kortex carries f32; the narrowing is the protocol's.
    #[allow(clippy::cast_possible_truncation)]
    let narrowed = v as f32;
    narrowed
}

pub(crate) fn to_message(zone: &ProtectionZone) -> kb::ProtectionZone {
    let (shape_type, dimensions) = match zone.shape {
        ZoneShape::Cylinder { radius_m, height_m } => {
            (ShapeType::Cylinder, vec![radius_m, height_m])
        }
        ZoneShape::Sphere { radius_m } => (ShapeType::Sphere, vec![radius_m]),
        ZoneShape::Box { size_m } => (ShapeType::RectangularPrism, size_m.to_vec()),
    };
    let [o0, o1, o2] = zone.base_from_zone_origin_m;
    let row = |r: [f64; 3]| RotationMatrixRow {
        column1: narrow(r[0]),
        column2: narrow(r[1]),
        column3: narrow(r[2]),
    };
    let [r1, r2, r3] = zone.base_from_zone_rotation;
    kb::ProtectionZone {
        handle: None,
        name: zone.name.clone(),
        application_data: String::new(),
        is_enabled: zone.enabled,
        shape: Some(kb::ZoneShape {
            shape_type: shape_type as i32,
            origin: Some(Point {
                x: narrow(o0),
                y: narrow(o1),
                z: narrow(o2),
            }),
            orientation: Some(RotationMatrix {
                row1: Some(row(r1)),
                row2: Some(row(r2)),
                row3: Some(row(r3)),
            }),
            dimensions: dimensions.into_iter().map(narrow).collect(),
            envelope_thickness: narrow(zone.envelope_thickness_m),
        }),
        limitations: Vec::new(),
        envelope_limitations: Vec::new(),
    }
}

pub(crate) fn from_message(message: &kb::ProtectionZone) -> Result<ProtectionZone, DriverError> {
    let bad = |detail: String| DriverError::Protocol { detail };
    let shape = message.shape.clone().unwrap_or_default();
    let dim = |i: usize| shape.dimensions.get(i).copied().map(f64::from);
    let missing = || {
        bad(format!(
            "protection zone {:?}: too few dimensions",
            message.name
        ))
    };
    let zone_shape = match shape.shape_type() {
        ShapeType::Cylinder => ZoneShape::Cylinder {
            radius_m: dim(0).ok_or_else(missing)?,
            height_m: dim(1).ok_or_else(missing)?,
        },
        ShapeType::Sphere => ZoneShape::Sphere {
            radius_m: dim(0).ok_or_else(missing)?,
        },
        ShapeType::RectangularPrism => ZoneShape::Box {
            size_m: [
                dim(0).ok_or_else(missing)?,
                dim(1).ok_or_else(missing)?,
                dim(2).ok_or_else(missing)?,
            ],
        },
        ShapeType::UnspecifiedShape => {
            return Err(bad(format!("protection zone {:?}: no shape", message.name)));
        }
    };
    let origin = shape.origin.unwrap_or_default();
    let rotation = shape.orientation.unwrap_or_default();
    let row = |r: Option<RotationMatrixRow>| {
        let r = r.unwrap_or_default();
        [
            f64::from(r.column1),
            f64::from(r.column2),
            f64::from(r.column3),
        ]
    };
    Ok(ProtectionZone {
        name: message.name.clone(),
        enabled: message.is_enabled,
        shape: zone_shape,
        base_from_zone_origin_m: [
            f64::from(origin.x),
            f64::from(origin.y),
            f64::from(origin.z),
        ],
        base_from_zone_rotation: [row(rotation.row1), row(rotation.row2), row(rotation.row3)],
        envelope_thickness_m: f64::from(shape.envelope_thickness),
    })
}

impl KortexDriver {
    /// Creates a protection zone on the robot; returns its handle identifier.
    pub async fn create_protection_zone(&self, zone: &ProtectionZone) -> Result<u32, DriverError> {
        let handle: ProtectionZoneHandle = self
            .link()?
            .rpc(
                uid::CREATE_PROTECTION_ZONE,
                "CreateProtectionZone",
                &to_message(zone),
            )
            .await
            .map_err(classify)?;
        Ok(handle.identifier)
    }

    /// Deletes the protection zone with handle `identifier`.
    pub async fn delete_protection_zone(&self, identifier: u32) -> Result<(), DriverError> {
        let handle = ProtectionZoneHandle {
            identifier,
            permission: 0,
        };
        self.link()?
            .rpc::<Empty>(uid::DELETE_PROTECTION_ZONE, "DeleteProtectionZone", &handle)
            .await
            .map_err(classify)?;
        Ok(())
    }

    /// Every protection zone on the robot, with its handle identifier, in the robot's order.
    pub async fn protection_zones(&self) -> Result<Vec<(u32, ProtectionZone)>, DriverError> {
        let list: ProtectionZoneList = self
            .link()?
            .rpc(
                uid::READ_ALL_PROTECTION_ZONES,
                "ReadAllProtectionZones",
                &Empty {},
            )
            .await?;
        list.protection_zones
            .iter()
            .map(|z| {
                Ok((
                    z.handle.as_ref().map_or(0, |h| h.identifier),
                    from_message(z)?,
                ))
            })
            .collect()
    }
}
