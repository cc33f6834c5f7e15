// GLSL only: the output of the visibility stages that place vertices in a shooter's map (the
// tessellation evaluation stage and the whole path's vertex stage): the position and the clip
// distance stereographic.h map_position gives.
#ifndef RADBAKE_MAP_VERTEX_H
#define RADBAKE_MAP_VERTEX_H

out gl_PerVertex {
  vec4 gl_Position;
  float gl_ClipDistance[1];
};

#endif
