# The go-forward arena of Fig. 3.8: a closed square; the robot starts in the upper-left
# corner heading for the lower-right one. 1.5 m x 1.5 m inside (the thesis gives no size).
name: go_forward
boxes:
  - [0, 0, 15.4, 0.2, 0]
  - [0, 15.2, 15.4, 15.4, 0]
  - [0, 0, 0.2, 15.4, 0]
  - [15.2, 0, 15.4, 15.4, 0]
start: {x: 1.2, y: 14.2, theta: -0.7853981633974483}
