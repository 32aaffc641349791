#pragma once
// mesh/'s name for the plain-array mesh of proto/mesh.hpp: what readers produce, writers consume,
// checks inspect and gpu/ hands over. mesh/model.hpp turns a repaired one into an OpenMesh mesh
// for topological work.

#include "proto/mesh.hpp"

namespace fusion::mesh {

using Vec3f = proto::Vec3f;
using Triangle = proto::Triangle;
using Arrays = proto::MeshArrays;

}  // namespace fusion::mesh
