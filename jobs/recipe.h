/* recipe.h — decomposition recipes: the list of steps of `lamina decompose
 * --step ...` / `--recipe FILE.json` and of a job's "decompose" step, turned
 * into the engine's decomposition (DESIGN.md §6). Implemented in
 * jobs/recipe.c. Every error is written into err as one line that names the
 * step (its index and text, or the JSON key path given as `where`). */
#ifndef LAM_RECIPE_H
#define LAM_RECIPE_H

#include <jansson.h>
#include <stddef.h>

#include "engine/lamina.h"

typedef struct lam_recipe lam_recipe; /* owns its steps, regions and id lists */

int lam_recipe_new(lam_recipe **out);
void lam_recipe_free(lam_recipe *r);
int lam_recipe_nsteps(const lam_recipe *r);
/* Calls fn for every file running r reads (id lists, base meshes). */
void lam_recipe_files(const lam_recipe *r, void (*fn)(void *, const char *), void *arg);

/* Appends one step from its command-line text, e.g. "poisson:sigma=1.0",
 * "membrane:region=sphere:0.1,0.2,0.3,0.05", "poisson:sigma=6.0,bdy=1",
 * "base:file=BASE.off". Returns 0, or -1 with err filled. Files named by the
 * step (id lists, base meshes) are checked to exist here and read by run. */
int lam_recipe_add_spec(lam_recipe *r, const char *spec, char *err, size_t errlen);

/* Appends one step from a JSON object {"smoother": "poisson", "sigma": 1.0,
 * ...} (the same keys as the spec text; unknown keys and wrong types are
 * errors naming `where`.key). Relative file paths are resolved against
 * base_dir (NULL: the working directory). Returns 0 or -1 with err. */
int lam_recipe_add_json(lam_recipe *r, const json_t *step, const char *where,
                        const char *base_dir, char *err, size_t errlen);

/* Loads a recipe file {"steps": [ ... ]} whose steps are objects as above
 * or spec strings. Syntax errors give the file, line and column. */
int lam_recipe_load(lam_recipe *r, const char *path, char *err, size_t errlen);

/* Runs the recipe on mesh m: base = the last surface, one level per step.
 * Returns a lam_status (message in ctx). */
int lam_recipe_run(lam_ctx *ctx, const lam_recipe *r, const lam_mesh *m, lam_stack **out);

/* The --help text listing every smoother and its parameters with defaults. */
extern const char lam_recipe_help[];

/* Loads a JSON file (job or recipe) with duplicate keys rejected; skips a
 * UTF-8 byte-order mark (editors on Windows write one) and refuses a
 * folder. On failure NULL and je as jansson fills it (line 0: no position). */
json_t *lam_json_load(const char *path, json_error_t *je);

#endif
