//! Pictures: colourised depth, error maps, normal maps as PNG.
