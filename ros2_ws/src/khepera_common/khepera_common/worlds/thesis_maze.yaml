# The environment used through chapters 3 and 4 of the thesis: listing of appendix A.1.1
# (Fig. A.3), box for box. Units of 10 cm (khepera_common.world.THESIS_UNIT_M): 2 m x 2 m.
# The listing adds Box(8,12,16.5,12.5,0) twice; it is kept once here.
name: thesis_maze
frame: screen            # the Java listing's y axis points down
boxes:
  - [0, 0, 20, 0.2, 0]
  - [0, 0, 0.2, 20, 0]
  - [0, 20, 20, 19.8, 0]
  - [20, 0, 19.8, 20, 0]
  - [0, 18, 2, 20, 0]
  - [1, 19, 3, 20, 0]
  - [16, 16, 20, 20, 0]
  - [15, 19, 16, 20, 0]
  - [8, 12.5, 13, 14, 0]
  - [8, 12, 16.5, 12.5, 0]
  - [8, 0, 8.5, 12, 0]
  - [16, 4, 16.5, 12, 0]
  - [11, 3.5, 16.5, 5, 0]
  - [8, 7.5, 13.5, 9, 0]
  - [0, 10, 2, 10.5, 0]
  - [6, 10, 8, 10.5, 0]
# Fig. A.5 starts the robot at (10.5, 10.5), heading 0 (to the right), in the small
# corridor with the wall on its back (section 3.3.4).
start: {x: 10.5, y: 10.5, theta: 0}
