/* test_levels_main.c — runs the level-kernel test groups in one process. */
#include "test_levels.h"

int main(void) {
  int failed = 0;
  failed += tl_group_polar();
  failed += tl_group_ops();
  failed += tl_group_agree();
  return failed != 0;
}
