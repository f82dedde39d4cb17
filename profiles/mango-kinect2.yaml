# Mango on tree from a Kinect v2 folder of frames (seed 002): lit fruit at about 2 m, night imaging.
# Input: a folder with camera.yaml (see docs/folder-input.md); depth registered to colour by fieldsize.
# Pixel numbers are the paper's, for the Kinect v2 colour camera at full resolution (f about 1060 px).
name: mango-kinect2
description: Mango from a Kinect v2 folder at 1.5-2.5 m at night; seed 002's chain (Otsu on L*, a*/b* window, stalk filter, ellipse tests, 2x2 centre depth, box thin-lens size).
detector:
  name: color
  options:
    class_name: mango
    ranges:
      - {hue_deg: [0, 360], saturation: [0.0, 1.0], value: [0.0, 1.0]}   # no HSV gate: the paper thresholds in Lab
    otsu_lightness: true     # Otsu on L* separates the lit fruit from the darker canopy
    lab_a: [-25, 25]         # then leaf and branch colours go: -25 <= a* <= 25 ...
    lab_b: [-20, 35]         # ... and -20 <= b* <= 35
    open_px: 0               # the paper's cleaning is by area, not by shape:
    close_px: 0
    min_area_px: 300         # area opening: objects under 300 px removed
    fill_holes_px: 300       # closing: holes under 300 px filled
    max_area_px: 20000
    stalk_filter_px: 8       # w = 8, some 14 mm at 2 m
    ellipse_tests:
      area_px: [640, 14200]  # the paper's 1000-8000 px at 2 m, scaled by (2 m / z)^2 to 1.5-2.5 m
      min_area_ratio: 0.97
      max_eccentricity: 0.75
      max_box_excess_px: 4   # the paper's value at 2 m
sampler:
  name: center-window
  options:
    window_px: 2             # mean of the 2x2 pixels at the box centre
    min_depth_mm: 800        # fruit nearer than 0.8 m: out_of_range, not sized (as in the paper)
    max_depth_mm: 4500       # nor beyond 4.5 m, the end of the Kinect v2 range (not in the paper)
    fallback_radius_px: 2    # not in the paper: a depth hole at the centre takes the nearest ring with depth
sizer:
  name: bbox-thin-lens       # the paper found the component's box more accurate than the ellipse axes
recording:
  rerun: true
  jpeg_quality: 85
  depth: true
