// Procedural worlds for the station simulator: a laboratory-like room and a
// farmhouse-like yard, after the two scenes of the seed paper (section 6).
#pragma once

#include <cstdint>
#include <random>
#include <string>

#include "simulators/scene.hpp"

namespace scanrig::sim {

enum class SceneKind { kLaboratory, kFarmhouse };

// Builds the world around a scanner at the origin (z up); Scene::build() done.
Scene make_world(SceneKind kind, uint32_t seed);

// Material helpers shared by the worlds and by tests that build their own scenes.
Material paint(std::mt19937& rng, const Vec3& colour);
Material marker_material(float half_size_m, float radius_m);

}  // namespace scanrig::sim
