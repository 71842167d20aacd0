"""Dataset file formats in, frames out: NYU Depth V2, KITTI raw, and synthetic scenes."""
