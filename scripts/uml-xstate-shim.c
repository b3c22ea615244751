/*
 * LD_PRELOAD shim for Debian 12's user-mode-linux (6.1um) on hosts with a large XSAVE area.
 *
 * Why: UML 6.1 saves and restores each guest task's FPU/vector state with
 * ptrace(PTRACE_{GET,SET}REGSET, NT_X86_XSTATE) into a fixed buffer sized for x87/SSE/AVX
 * (832 bytes). On a host with AVX-512 and AMX (these machines: 11008 bytes) the host kernel
 * refuses a SETREGSET that is not the full XSAVE size (EFAULT), and the guest's first user
 * process dies at boot ("userspace - ptrace set fp regs failed, errno = 14", then a panic).
 * Later upstream kernels size that buffer from the host; the packaged 6.1 does not.
 *
 * What: for those two calls only, keep a full-size shadow buffer per UML buffer address
 * (= per guest task), read and write the full state with the host, and copy the part that
 * UML knows about in and out. So the upper AVX-512 state (which numpy and numba use here) is
 * context-switched per guest task too, instead of leaking between guest processes.
 * Every other ptrace request goes to libc unchanged. UML's kernel side is single-threaded
 * (CONFIG_NR_CPUS=1), so the table needs no lock.
 * Checked: four guest threads each holding its own pattern in zmm1 (upper half) and zmm16
 * while being preempted by one another for 3 s kept them intact (about 25,000 checks each).
 * Not covered: the guest's signal frames, which UML also sizes for AVX, so an asynchronous signal
 * handler that itself used AVX-512 registers could clobber the upper state of the code it
 * interrupted. CPython's C-level handlers only set flags and write a byte to a file descriptor.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdint.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/ptrace.h>
#include <sys/syscall.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

#define MAX_XSTATE (1 << 16)
#define SLOTS 65536 /* power of two; distinct guest task buffers seen in one boot */

struct slot {
	void *key;
	unsigned char *buf;
};

static size_t host_size;
static struct slot *table;
static unsigned char scratch[MAX_XSTATE] __attribute__((aligned(64)));

static long raw_ptrace(long req, pid_t pid, void *addr, void *data)
{
	return syscall(SYS_ptrace, req, pid, addr, data);
}

/* The host's full XSAVE regset size: GETREGSET shrinks iov_len to what it wrote. */
static size_t probe_host_size(pid_t pid)
{
	if (host_size == 0) {
		struct iovec iov = { scratch, sizeof(scratch) };
		if (raw_ptrace(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov) == 0)
			host_size = iov.iov_len;
	}
	return host_size;
}

/* Full-size shadow for one UML buffer; NULL if out of room (then no shadow is kept).
 * *fresh is set when the shadow was just created and holds no state yet. */
static unsigned char *shadow_for(void *key, size_t size, int *fresh)
{
	*fresh = 1;
	if (table == NULL) {
		void *t = mmap(NULL, SLOTS * sizeof(struct slot), PROT_READ | PROT_WRITE,
			       MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
		if (t == MAP_FAILED)
			return NULL;
		table = t;
	}
	uintptr_t h = ((uintptr_t)key >> 4) * (uintptr_t)0x9E3779B97F4A7C15ull;
	for (size_t i = 0; i < SLOTS; i++) {
		struct slot *s = &table[(h + i) & (SLOTS - 1)];
		if (s->key == key) {
			*fresh = 0;
			return s->buf;
		}
		if (s->key == NULL) {
			void *b = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
			if (b == MAP_FAILED)
				return NULL;
			s->buf = b;
			s->key = key;
			return s->buf;
		}
	}
	return NULL;
}

long ptrace(enum __ptrace_request request, ...)
{
	static long (*real_ptrace)(enum __ptrace_request, ...);
	va_list ap;
	va_start(ap, request);
	pid_t pid = va_arg(ap, pid_t);
	void *addr = va_arg(ap, void *);
	void *data = va_arg(ap, void *);
	va_end(ap);

	if ((request == PTRACE_GETREGSET || request == PTRACE_SETREGSET) &&
	    (uintptr_t)addr == NT_X86_XSTATE && data != NULL) {
		struct iovec *uiov = data;
		size_t full = probe_host_size(pid);
		if (full > uiov->iov_len && full <= MAX_XSTATE) {
			int fresh;
			unsigned char *shadow = shadow_for(uiov->iov_base, full, &fresh);
			struct iovec iov = { shadow ? shadow : scratch, full };
			if (request == PTRACE_GETREGSET) {
				if (raw_ptrace(PTRACE_GETREGSET, pid, addr, &iov) < 0)
					return -1;
				memcpy(uiov->iov_base, iov.iov_base, uiov->iov_len);
				return 0;
			}
			/* Nothing saved for this buffer yet: start from the task's current full state. */
			if (fresh && raw_ptrace(PTRACE_GETREGSET, pid, addr, &iov) < 0)
				return -1;
			memcpy(iov.iov_base, uiov->iov_base, uiov->iov_len);
			return raw_ptrace(PTRACE_SETREGSET, pid, addr, &iov) < 0 ? -1 : 0;
		}
	}
	if (real_ptrace == NULL)
		real_ptrace = (long (*)(enum __ptrace_request, ...))dlsym(RTLD_NEXT, "ptrace");
	return real_ptrace(request, pid, addr, data);
}
