NAME:tiny_ceil
TYPE : TSP
COMMENT : 3-4-5 triangle, a point at distance 2.5 from three corners, and (1, 1)

DIMENSION :5
EDGE_WEIGHT_TYPE:CEIL_2D
NODE_COORD_SECTION
1 0 0
2 3 0
  3   0.0   4.0

4 1.5 2
5 1 1
EOF
