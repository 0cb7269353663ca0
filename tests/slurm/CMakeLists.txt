# tests/slurm — a job submitted through jobs/slurm/ to a real single-node
# Slurm started by the test (root needed; LAMINA_SKIP_SLURM=1 skips: exit 77).
add_test(NAME test_slurm COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_slurm.sh $<TARGET_FILE:lamina>)
set_tests_properties(test_slurm PROPERTIES LABELS slurm SKIP_RETURN_CODE 77 TIMEOUT 900)
# jobs/slurm/submit.sh against stand-ins for sbatch and scontrol (no cluster)
add_test(NAME test_submit COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_submit.sh $<TARGET_FILE:lamina>)
set_tests_properties(test_submit PROPERTIES TIMEOUT 300)
