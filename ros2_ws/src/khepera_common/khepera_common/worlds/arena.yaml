# A closed square arena, 1 m x 1 m inside walls 2 cm thick, with the movable red ball.
name: arena
boxes:
  - [0, 0, 10.4, 0.2, 0]
  - [0, 10.2, 10.4, 10.4, 0]
  - [0, 0, 0.2, 10.4, 0]
  - [10.2, 0, 10.4, 10.4, 0]
ball: {x: 7.2, y: 5.2, radius: 0.3}
start: {x: 2.2, y: 5.2, theta: 0}
