/*
 * A QEMU TCG plugin that counts the guest instructions executed, per translated block:
 * at exit it prints "total N" and, for every block start address, "ADDR INSTRUCTIONS"
 * (executions times the block's length), so that a script can add them up by function
 * with the image's symbol table (scripts/insn-count/by-symbol.py).
 *
 * Build: gcc -shared -fPIC -O2 -o insn_count.so insn_count.c
 * Run:   qemu-aarch64 -plugin ./insn_count.so,out=FILE PROGRAM  (or qemu-system-arm ...)
 *
 * The few declarations of QEMU's plugin API it uses are written out below (the API's
 * version 1, which QEMU 7.2 supports); they are resolved against the QEMU binary when
 * it loads the plugin.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef uint64_t qemu_plugin_id_t;
typedef struct qemu_info_t qemu_info_t;
struct qemu_plugin_tb;
enum qemu_plugin_op { QEMU_PLUGIN_INLINE_ADD_U64 };
typedef void (*tb_trans_cb)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);
typedef void (*atexit_cb)(qemu_plugin_id_t id, void *userdata);
void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, tb_trans_cb cb);
void qemu_plugin_register_vcpu_tb_exec_inline(struct qemu_plugin_tb *tb, enum qemu_plugin_op op,
                                              void *ptr, uint64_t imm);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, atexit_cb cb, void *userdata);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
uint64_t qemu_plugin_tb_vaddr(const struct qemu_plugin_tb *tb);

__attribute__((visibility("default"))) int qemu_plugin_version = 1;

/* One counter per (block start, block length): a block retranslated with the same
 * start and length keeps its counter. Open addressing, never resized. */
#define SLOTS (1 << 20)
struct slot {
    uint64_t vaddr;
    uint64_t n;
    uint64_t executions;
};
static struct slot *slots;
static const char *out_path;

static struct slot *find(uint64_t vaddr, uint64_t n) {
    uint64_t h = (vaddr * 0x9E3779B97F4A7C15ull) ^ n;
    for (uint64_t i = 0; i < SLOTS; i++) {
        struct slot *s = &slots[(h + i) & (SLOTS - 1)];
        if (s->n == 0) {
            s->vaddr = vaddr;
            s->n = n;
            return s;
        }
        if (s->vaddr == vaddr && s->n == n) {
            return s;
        }
    }
    fprintf(stderr, "insn_count: more than %d blocks\n", SLOTS);
    exit(1);
}

static void on_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb) {
    (void)id;
    struct slot *s = find(qemu_plugin_tb_vaddr(tb), qemu_plugin_tb_n_insns(tb));
    qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &s->executions, 1);
}

static void on_exit_(qemu_plugin_id_t id, void *userdata) {
    (void)id;
    (void)userdata;
    FILE *f = out_path ? fopen(out_path, "w") : stderr;
    if (!f) {
        perror("insn_count");
        return;
    }
    uint64_t total = 0;
    for (uint64_t i = 0; i < SLOTS; i++) {
        total += slots[i].n * slots[i].executions;
    }
    fprintf(f, "total %llu\n", (unsigned long long)total);
    for (uint64_t i = 0; i < SLOTS; i++) {
        if (slots[i].executions) {
            fprintf(f, "%llx %llu\n", (unsigned long long)slots[i].vaddr,
                    (unsigned long long)(slots[i].n * slots[i].executions));
        }
    }
    if (f != stderr) {
        fclose(f);
    }
}

__attribute__((visibility("default"))) int qemu_plugin_install(qemu_plugin_id_t id,
                                                               const qemu_info_t *info,
                                                               int argc, char **argv) {
    (void)info;
    for (int i = 0; i < argc; i++) {
        if (strncmp(argv[i], "out=", 4) == 0) {
            out_path = argv[i] + 4;
        }
    }
    slots = calloc(SLOTS, sizeof *slots);
    if (!slots) {
        return 1;
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate);
    qemu_plugin_register_atexit_cb(id, on_exit_, NULL);
    return 0;
}
