# The default profile: ripe to breaker tomatoes seen by a RealSense D435 at 0.3-1 m (seed 000's setup),
# located and sized with fieldsize's own methods (docs/benchmarks/accuracy.md compares them with the papers').
name: tomato-d435
description: Tomatoes (red to yellow-orange) with a RealSense D435 at 0.3-1 m; fieldsize's spheroid-cap centre and surface-corrected size.
detector:
  name: color
  options:
    class_name: tomato
    ranges:
      - {hue_deg: [330, 60], saturation: [0.4, 1.0], value: [0.15, 1.0]}   # red (ripe) to yellow-orange (breaker)
    # Tan, sand, soil, bark, cork and grey pass that HSV box (HSV calls dark or pale orange saturated) but have
    # little CIE chroma: keep C* >= max(20, 0.55 (L* + 16)); the ratio is the same in sun and shade. Ripe and
    # half-ripe tomatoes measure 0.8-1.4, breakers about 0.6, tan/sand/soil/bark 0.25-0.5. Reddish browns (dead
    # leaves, reddish wood, 0.55-0.7) overlap breakers and are left to the depth check; 0.7 rejects them too
    # when breakers need not be found (docs/methods.md, "Colour detector").
    min_chroma: 20
    min_chroma_ratio: 0.55
    # Regions down to 0.35 (above tan and grey) that hold no such blob, a pale breaker's blush or a fruit the
    # camera's white balance greyed, are offered as weak evidence: kept only where the depth check finds a
    # fruit there, never without depth (soil and wood share these colours).
    weak_chroma_ratio: 0.35
    fill_clipped: true      # a blown-out highlight (night flash, sun) bordered by fruit colour is fruit
    open_px: 3
    close_px: 7
    min_area_px: 150
    areas_at_fx: 615        # the areas are for a D435 at 640x480; a 1920x1080 frame (fx 1380) scales them by 5
    split_touching: true    # touching fruit become one detection each
    split_depth_edges: true # a fruit hiding part of another: cut the blob at the depth step
    max_detections: 100     # the largest 100 blobs: bounds the full-frame masks (12 MB each at 12 MP)
    # A fruit the light greyed or paled (a breaker in the flash, a white-balanced shade) still stands out in
    # front of its surroundings: such regions of red to yellow (hue 330-70, not foliage) are offered as weak
    # evidence, counted only where the depth check finds a fruit (docs/methods.md, "Depth proposals").
    depth_proposals: true
sampler:
  name: spheroid-cap
  options:
    depth_offset_mm: 4.2     # the D435's depth origin to front glass (seed 000)
sizer:
  name: surface-corrected
tracker:
  name: iou-3d             # one record per fruit in fruits.csv; track_id in detections.csv
# Is each detection a fruit at all? A body that steps back from its surroundings along its outline, at
# 0.15-2.5 m, 18-120 mm across (small cherry to large beefsteak tomatoes, with room for a size measured a
# few mm short); what fails is flagged not_fruit, kept in detections.csv and left out of fruits.csv and
# the sizes.
depth_check:
  enabled: true
  distance_mm: [150, 2500]
  size_mm: [18, 120]
recording:
  rerun: true
  jpeg_quality: 85
  depth: true
# Mass from height and width: a spheroid of density 1 g/cm^3 has M = (pi/6) L W^2 = 0.52 L W^2 (g, cm).
mass:
  k: 0.52
  length: height
# Size classes for `fieldsize export`: the EU size scale for round tomatoes by maximum diameter of the
# equatorial section (Regulation (EU) No 543/2011, Annex I Part B, part 10); under 35 mm is undersize.
grades:
  eu-diameter:
    axis: width
    description: EU size scale of round tomatoes by diameter (Reg. (EU) 543/2011)
    classes:
      - {name: undersize, max_mm: 35}
      - {name: 35-40, max_mm: 40}
      - {name: 40-47, max_mm: 47}
      - {name: 47-57, max_mm: 57}
      - {name: 57-67, max_mm: 67}
      - {name: 67-82, max_mm: 82}
      - {name: 82-102, max_mm: 102}
      - {name: 102+}
