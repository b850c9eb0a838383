# He et al., Sensors 2024 (PEEMEF-DARC), Table 1: average path length (m) of 1000 random tasks in each of
# four environments. Algorithms the paper lists no figure for in an environment are left out.
# The environments as darcjax arenas: the two training corridors (Environment-1: 3 m wide, Fig. 9;
# Environment-2: 2 m wide, Fig. 10) and the two test layouts added after training (Environment-3 and -4,
# Fig. 12c,d), whose analogues in darcjax are the same corridors with their obstacles moved.
source: "He et al., Sensors 2024, 24, 5925, Table 1"
environments:
  Environment-1: corridor_3m
  Environment-2: corridor_2m
  Environment-3: corridor_3m_test
  Environment-4: corridor_2m_test
path_length_m:  # algorithm (darcjax's agent.algo / config name where it has one) -> arena -> metres
  peemef_darc: {corridor_3m: 12.32, corridor_2m: 13.56, corridor_3m_test: 12.93, corridor_2m_test: 13.24}
  gd: {corridor_3m: 13.02, corridor_2m: 13.95, corridor_3m_test: 13.35, corridor_2m_test: 14.05}
  crop: {corridor_3m: 12.68, corridor_2m: 14.14, corridor_3m_test: 13.31, corridor_2m_test: 14.01}
  hyc_ddpg: {corridor_3m: 13.59, corridor_2m: 14.87, corridor_3m_test: 14.05, corridor_2m_test: 15.11}
  ppo: {corridor_3m: 12.86, corridor_3m_test: 13.50}
  da_ddpg: {corridor_3m: 14.65, corridor_3m_test: 15.38}
