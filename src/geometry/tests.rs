//! Tests across the module: CSG, transforms, walls, specs.
