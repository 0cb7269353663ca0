/* common.cl — PLACEHOLDER */
