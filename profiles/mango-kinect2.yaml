# Mango on tree from a Kinect v2 folder of frames (seed 002): lit fruit at about 2 m, night imaging.
# Input: a folder with camera.yaml (see docs/folder-input.md); depth registered to colour by fieldsize.
name: mango-kinect2
description: Mango (green-yellow to red blush) from a Kinect v2 folder at 1.5-2.5 m; seed 002's colour segmentation, box-centre depth and thin-lens size.
detector:
  name: color
  options:
    class_name: mango
    ranges:
      - {hue_deg: [20, 75], saturation: [0.25, 1.0], value: [0.2, 1.0]}   # yellow to yellow-green skin
      - {hue_deg: [340, 20], saturation: [0.3, 1.0], value: [0.2, 1.0]}   # red blush
    otsu_lightness: true     # seed 002: Otsu on L* separates the lit fruit from the canopy
    open_px: 3
    close_px: 5
    min_area_px: 300         # seed 002's area opening: objects under 300 px removed
    max_area_px: 20000
sampler:
  name: center-point
  options:
    fallback_radius_px: 1    # seed 002 averages 2x2 pixels at the box centre; a neighbour fills a hole
sizer:
  name: bbox-thin-lens
recording:
  rerun: true
  jpeg_quality: 85
  depth: true
