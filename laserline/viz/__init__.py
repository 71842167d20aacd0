"""Previews of records: images, depth colour maps, scan overlays and top views (cv2 only)."""
