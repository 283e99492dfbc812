; ===========================================================================================================
; rescuemap embedded deconvolution, appended to kernel.asm (the host assembles the two together when the kernel
; deconvolves: KernelConfig.deconvolve): it uses the kernel's transform, cone, line and store, and its names.
; Entry points: dv_init (once, after store_init), sonar_push, sonar_deconvolve (below).
; ===========================================================================================================
; THE DECONVOLUTION (the desktop's rescuemap.mapping.deconvolve: local planes, refined, and virtual rays).
; A raster's sonar stops go into a ring buffer (sonar_push: the sensor origin and axis as the transform gives them,
; the reading in voxel units, its status); a stop without an echo is fused as its cone there and then. The host
; then names a buffered stop whose neighbours are all in the buffer (dv_tgt: with a serpentine raster of W stops a
; row and neighbours within 2.5 steps, 2 W + 2 stops behind the newest, so RSIZE >= 4 W + 5) and calls
; sonar_deconvolve: the stop's neighbours (axes within the radius, origins within the tolerance: every entry of
; the buffer is tested), the least-squares gradient of the range over the consistent ones in the tangent plane of
; the axis (the sphere's log map; angles in half angles, so that their squares keep their precision in Q16.16),
; the incidence, touch direction, normal and distance of the plane, refined by REFINE Gauss-Newton steps
; (dv_refine, below) and anchored to its echo; then the virtual rays: the cone's
; sub-directions on rings (1 + 3 n (n + 1) of them, n = min(ceil(beta A / voxel), RCAP)) whose plane range lies in
; the echo band and short of the max range, less those a neighbour's Region II holds, each fused as a line
; reading (rd_band, line_build) with the error max(ESCALE E(D), GRAZE / max(cos, CMIN)) voxels.
; Memory: 8 words a buffered stop (origin 3, axis 3, reading, status), 3 a neighbour (NBMAX: its index and what it
; carves to; the fit's neighbours' indices for the refinement), 5 a logged ray (RLOG: direction, range, error,
; for the host's cross-check), and the variables.
.const RSIZE 512            ; ring buffer entries (a power of two); RMASK = RSIZE - 1
.const RMASK 511
.const NBMAX 32             ; neighbours kept at most (the desktop's max_neighbours; the first in buffer order)
.const COSRAD 0.994q        ; cos of the neighbours' radius (radius_half_angles beta)
.const OTOL 2.5q            ; their origins within this of the stop's (voxel units)
.const TANMI 2.747q         ; tan(max_incidence): the range change a consistent neighbour may show
.const SPRMIN 0.0977q       ; (radius_half_angles / 8)^2: the least spread of the offsets (half angles^2)
.const BETA 0.0436q         ; beta (rad)
.const TWOPI 6.2832q
.const RCAP 11              ; rings at most (1 + 3 RCAP (RCAP + 1) <= max_rays)
.const EBAND 1.366q         ; the echo band beyond E(A): half a voxel (a cone's centres) and a half diagonal
.const CMARG 0.5q           ; a neighbour carves to its echo less its error and this (voxels)
.const ESCALE 0.5q          ; a ray's Region I: max(ESCALE E(D), GRAZE / max(cos, CMIN)) voxels
.const GRAZE 1q
.const CMIN 0.2q
.const RLOG 400             ; rays logged a stop at most (RLOGW = 5 RLOG words)
.const RLOGW 2000
.const NBIG -2147483647
.const PCONE 0              ; the form: 1 the plane cone (one reading over the cone's voxels), 0 the virtual rays
.const PSH 2                ; the plane cone's products d r and cap g in 2^-PSH voxels^2 (host: QSH + 1)
.const PCBALL 2.5q          ; the plane cone's ball: r <= A + the echo band + PCBALL voxels
.const PCEPS 4096           ; 1/16 voxel: a neighbour carves the plane only if its reach passes d_j - PCEPS
.space dv_ox RSIZE
.space dv_oy RSIZE
.space dv_oz RSIZE
.space dv_ux RSIZE
.space dv_uy RSIZE
.space dv_uz RSIZE
.space dv_r RSIZE
.space dv_st RSIZE
.space dv_nb NBMAX
.space dv_nr NBMAX
.space dv_us NBMAX
.space dv_log RLOGW
.var dv_head dv_tgt dv_fit dv_cnt dv_nbn dv_nlog dv_nring dv_psi dv_d dv_gn
.var dvOXB dvOYB dvOZB dvUXB dvUYB dvUZB dvRB dvSTB dvNBB dvNRB dvLOGB dvst dvUSB
.var dvkx dvky dvkz dvux dvuy dvuz dvkr dvkst dvkE dvband
.var dve1x dve1y dve1z dve2x dve2y dve2z dvbx dvby dvbz dvcx dvcy dvcz dvax dvay dvaz dvwx dvwy dvwz dvrax
.var dvj dvjx dvjy dvjz dvjux dvjuy dvjuz dvjr dvjst dvjE dvjre dvc dvp1 dvp2 dvsn dvang dvd1 dvd2 dvdr dvdn dvre
.var dvS1 dvS2 dvS11 dvS12 dvS22 dvB1 dvB2 dvmq dvm1 dvm2 dva dvb dvcc dvlmin dvkq dvG1 dvG2
.var dvt0x dvt0y dvt0z dvtgx dvtgy dvtgz dvtcx dvtcy dvtcz dvnx dvny dvnz dvs0x dvs0y dvs0z dvcp dvsp
.var dvri dvrk dvnk dvodd dval dvca dvsa dvazi dvcaz dvsaz dvw1 dvw2 dvvx dvvy dvvz dvcn dvdist dvhx dvhy dvhz
.var dvni dvcarv dvq1 dvq2 dvq3 dvdq dvqa

dv_init:                    ; once, after store_init: the buffer's addresses (its words start at 0: no stop)
    ma dv_ox dvOXB
    ma dv_oy dvOYB
    ma dv_oz dvOZB
    ma dv_ux dvUXB
    ma dv_uy dvUYB
    ma dv_uz dvUZB
    ma dv_r dvRB
    ma dv_st dvSTB
    ma dv_nb dvNBB
    ma dv_nr dvNRB
    ma dv_us dvUSB
    ma dv_log dvLOGB
    mov dv_head 0
    ret

; sonar_push: the stop into the ring buffer at dv_head; a stop without an echo (a no-return) is fused as its cone.
sonar_push:
    mov mx SONAR_MX
    mov mz SONAR_MZ
    call xf_transform
    mov A sonar
    call rd_common
    ifl2 A RV dv_echo dv_noecho
    add dvOXB dv_head t
    vm sx t
    add dvOYB dv_head t
    vm sy t
    add dvOZB dv_head t
    vm sz t
    add dvUXB dv_head t
    vm dx t
    add dvUYB dv_head t
    vm dy t
    add dvUZB dv_head t
    vm dz t
    add dvRB dv_head t
    vm A t
    add dvSTB dv_head t
    vm dvst t
    add dv_head 1 dv_head
    and dv_head RMASK dv_head
    ife dvst 2 dv_cone
    ret

dv_echo:
    mov dvst 1
    ret

dv_noecho:
    mov dvst 2
    ret

dv_cone:                    ; the cone of a stop without an echo (sonar_reading, the transform done)
    mov A sonar
    call rd_cone
    mov ccol KHEAD
    call cone_build
    ret

; sonar_deconvolve: the buffered stop dv_tgt, if an echo: its plane and its virtual rays.
sonar_deconvolve:
    and dv_tgt RMASK dv_tgt
    add dvSTB dv_tgt t
    mv t dvkst
    mov dv_nlog 0
    mov dv_fit 0
    mov dv_cnt 0
    mov dv_nbn 0
    ifner dvkst 1
    add dvOXB dv_tgt t
    mv t dvkx
    add dvOYB dv_tgt t
    mv t dvky
    add dvOZB dv_tgt t
    mv t dvkz
    add dvUXB dv_tgt t
    mv t dvux
    add dvUYB dv_tgt t
    mv t dvuy
    add dvUZB dv_tgt t
    mv t dvuz
    add dvRB dv_tgt t
    mv t dvkr
    mov PFMAX ONE           ; rd_common's, for the rays' lines
    mov SHV SSH
    mulq RMAX INVRES RV
    mulq dvkr EMAX t1       ; E(A), voxel units
    divq t1 RMAX dvkE
    call dv_w_u
    call dv_basis
    call dv_scan
    call dv_plane
    mov dvrax dvkr          ; the range at the axis: the reading, unless the refinement moves the plane
    ift dv_fit dv_refine
    ift2 PCONE dv_pcone dv_rays ; the form (Deconvolution.form): the plane cone or the virtual rays
    ret

; dv_basis: e1, e2 with (w, e1, e2) right-handed for the unit vector w (dvwx, dvwy, dvwz): e1 = w x (the world
; axis least aligned with w, the first on a tie), normalised (the desktop's tangent_basis).
dv_basis:
    abs dvwx dvax
    abs dvwy dvay
    abs dvwz dvaz
    min dvay dvaz t1
    ifle2 dvax t1 dv_hx dv_hyz
    hyp dve1x dve1y t1
    hyp t1 dve1z t1
    divq dve1x t1 dve1x
    divq dve1y t1 dve1y
    divq dve1z t1 dve1z
    mov dvbx dve1x
    mov dvby dve1y
    mov dvbz dve1z
    call dv_cross
    mov dve2x dvcx
    mov dve2y dvcy
    mov dve2z dvcz
    ret

dv_hyz:
    ifle2 dvay dvaz dv_hy dv_hz
    ret

dv_hx:                      ; w x e_x
    mov dve1x 0
    mov dve1y dvwz
    neg dvwy dve1z
    ret

dv_hy:                      ; w x e_y
    neg dvwz dve1x
    mov dve1y 0
    mov dve1z dvwx
    ret

dv_hz:                      ; w x e_z
    mov dve1x dvwy
    neg dvwx dve1y
    mov dve1z 0
    ret

dv_cross:                   ; (dvcx, dvcy, dvcz) = w x (dvbx, dvby, dvbz)
    mulq dvwy dvbz t1
    mulq dvwz dvby t2
    sub t1 t2 dvcx
    mulq dvwz dvbx t1
    mulq dvwx dvbz t2
    sub t1 t2 dvcy
    mulq dvwx dvby t1
    mulq dvwy dvbx t2
    sub t1 t2 dvcz
    ret

dv_w_u:                     ; w = the stop's axis u
    mov dvwx dvux
    mov dvwy dvuy
    mov dvwz dvuz
    ret

; dv_scan: every buffered stop but the target: a neighbour if its axis is within the radius and its origin within
; the tolerance (the first NBMAX, with what each carves to); an echo among them enters the fit if consistent.
dv_scan:
    mov dvS1 0
    mov dvS2 0
    mov dvS11 0
    mov dvS12 0
    mov dvS22 0
    mov dvB1 0
    mov dvB2 0
    mov dvj 0
    wl dvj RSIZE dv_scan_one
    ret

dv_scan_one:
    call dv_candidate
    add dvj 1 dvj
    ret

dv_candidate:
    ifer dvj dv_tgt
    add dvUXB dvj t
    mv t dvjux
    add dvUYB dvj t
    mv t dvjuy
    add dvUZB dvj t
    mv t dvjuz
    mulq dvjux dvux dvc     ; cos of the angle between the axes
    mulq dvjuy dvuy t1
    add dvc t1 dvc
    mulq dvjuz dvuz t1
    add dvc t1 dvc
    iflr dvc COSRAD
    add dvOXB dvj t
    mv t dvjx
    add dvOYB dvj t
    mv t dvjy
    add dvOZB dvj t
    mv t dvjz
    sub dvjx dvkx t1
    sub dvjy dvky t2
    sub dvjz dvkz t3
    hyp t1 t2 t1
    hyp t1 t3 t1
    ifgr t1 OTOL
    ifger dv_nbn NBMAX
    add dvRB dvj t
    mv t dvjr
    add dvSTB dvj t
    mv t dvjst
    mov dvjre NBIG          ; carves nothing, unless an echo (to r - E - CMARG) or a no-return (to R - CMARG)
    ife dvjst 1 dv_reach_echo
    ife dvjst 2 dv_reach_none
    add dvNBB dv_nbn t
    vm dvj t
    add dvNRB dv_nbn t
    vm dvjre t
    add dv_nbn 1 dv_nbn
    ife dvjst 1 dv_fit_one
    ret

dv_reach_echo:
    mulq dvjr EMAX t1
    divq t1 RMAX dvjE
    sub dvjr dvjE dvjre
    sub dvjre CMARG dvjre
    ret

dv_reach_none:
    sub RV CMARG dvjre
    ret

; dv_fit_one: the neighbour's offset (d1, d2) = (uj . e1, uj . e2) angle / sin(angle), in half angles (the log
; map); it enters the sums if |r_j - r_k| <= max(r_j, r_k) tan(max_incidence) |delta| + E_j + E_k.
dv_fit_one:
    mulq dvjux dve1x dvp1
    mulq dvjuy dve1y t1
    add dvp1 t1 dvp1
    mulq dvjuz dve1z t1
    add dvp1 t1 dvp1
    mulq dvjux dve2x dvp2
    mulq dvjuy dve2y t1
    add dvp2 t1 dvp2
    mulq dvjuz dve2z t1
    add dvp2 t1 dvp2
    hyp dvp1 dvp2 dvsn
    atan2 dvsn dvc dvang
    mov dvd1 0
    mov dvd2 0
    ifg dvsn 0 dv_logmap
    sub dvjr dvkr dvdr
    hyp dvd1 dvd2 dvdn
    max dvjr dvkr t1
    mulq t1 TANMI t1
    mulq dvdn BETA t2
    mulq t1 t2 dvre
    add dvre dvjE dvre
    add dvre dvkE dvre
    abs dvdr t1
    ifgr t1 dvre
    add dvUSB dv_cnt t      ; the fit's neighbours, for the refinement
    vm dvj t
    add dv_cnt 1 dv_cnt
    add dvS1 dvd1 dvS1
    add dvS2 dvd2 dvS2
    mulq dvd1 dvd1 t1
    add dvS11 t1 dvS11
    mulq dvd1 dvd2 t1
    add dvS12 t1 dvS12
    mulq dvd2 dvd2 t1
    add dvS22 t1 dvS22
    mulq dvd1 dvdr t1
    add dvB1 t1 dvB1
    mulq dvd2 dvdr t1
    add dvB2 t1 dvB2
    ret

dv_logmap:
    divq dvang dvsn t1
    mulq t1 INVB t1
    mulq dvp1 t1 dvd1
    mulq dvp2 t1 dvd2
    ret

; dv_plane: fitted when at least 3 neighbours entered and the offsets' covariance has its least eigenvalue at
; least SPRMIN; then G from the normal equations (G = 0 otherwise: the plane facing the axis). psi = atan(|G| / r),
; t0 the unit gradient, touch w = cos(b) u - sin(b) t0, tangent sin(b) u + cos(b) t0, normal cos(psi) w -
; sin(psi) tangent, distance r cos(psi) (G in voxels a half angle: |G| / r in 1/rad is |G| / (beta r)).
dv_plane:
    ifge dv_cnt 3 dv_spread
    mov dvG1 0
    mov dvG2 0
    ift dv_fit dv_solve
    hyp dvG1 dvG2 dv_gn
    ife2 dv_gn 0 dv_flat dv_tilted
    ret

dv_spread:
    shl dv_cnt 16 dvmq
    divq dvS1 dvmq dvm1
    divq dvS2 dvmq dvm2
    divq dvS11 dvmq dva
    mulq dvm1 dvm1 t1
    sub dva t1 dva
    divq dvS12 dvmq dvb
    mulq dvm1 dvm2 t1
    sub dvb t1 dvb
    divq dvS22 dvmq dvcc
    mulq dvm2 dvm2 t1
    sub dvcc t1 dvcc
    add dva dvcc t1
    shr t1 1 t1
    sub dva dvcc t2
    shr t2 1 t2
    hyp t2 dvb t3
    sub t1 t3 dvlmin
    ifge dvlmin SPRMIN dv_fitted
    ret

dv_fitted:
    mov dv_fit 1
    ret

dv_solve:                   ; [S11 S12; S12 S22] G = B by one elimination (S22 > 0 and the pivot > 0: the spread)
    divq dvS12 dvS22 dvkq
    mulq dvkq dvB2 t1
    sub dvB1 t1 t1
    mulq dvkq dvS12 t2
    sub dvS11 t2 t2
    divq t1 t2 dvG1
    mulq dvS12 dvG1 t1
    sub dvB2 t1 t1
    divq t1 dvS22 dvG2
    ret

dv_flat:                    ; G = 0: the plane facing the axis
    mov dvt0x dve1x
    mov dvt0y dve1y
    mov dvt0z dve1z
    mov dv_psi 0
    mov dvnx dvux
    mov dvny dvuy
    mov dvnz dvuz
    mov dv_d dvkr
    ret

dv_tilted:
    divq dvG1 dv_gn t1
    divq dvG2 dv_gn t2
    mulq t1 dve1x dvt0x
    mulq t2 dve2x t3
    add dvt0x t3 dvt0x
    mulq t1 dve1y dvt0y
    mulq t2 dve2y t3
    add dvt0y t3 dvt0y
    mulq t1 dve1z dvt0z
    mulq t2 dve2z t3
    add dvt0z t3 dvt0z
    mulq dvkr BETA t1
    atan2 dv_gn t1 dv_psi
    cos dv_psi dvcp
    sin dv_psi dvsp
    mulq COSB dvux t1       ; touch and tangent, then the normal, x
    mulq SINB dvt0x t2
    sub t1 t2 dvtcx
    mulq SINB dvux t1
    mulq COSB dvt0x t2
    add t1 t2 dvtgx
    mulq dvcp dvtcx t1
    mulq dvsp dvtgx t2
    sub t1 t2 dvnx
    mulq COSB dvuy t1       ; y
    mulq SINB dvt0y t2
    sub t1 t2 dvtcy
    mulq SINB dvuy t1
    mulq COSB dvt0y t2
    add t1 t2 dvtgy
    mulq dvcp dvtcy t1
    mulq dvsp dvtgy t2
    sub t1 t2 dvny
    mulq COSB dvuz t1       ; z
    mulq SINB dvt0z t2
    sub t1 t2 dvtcz
    mulq SINB dvuz t1
    mulq COSB dvt0z t2
    add t1 t2 dvtgz
    mulq dvcp dvtcz t1
    mulq dvsp dvtgz t2
    sub t1 t2 dvnz
    mulq dvkr dvcp dv_d
    ret

; dv_rays: ring i of n (i = 0: the axis) at alpha = beta i / n, 6 i azimuths (k + (i mod 2) / 2) 2 pi / (6 i) from
; t0 (the gradient, the azimuth the desktop starts from), about the axis: v = cos(a) u + sin(a) (cos(az) t0 +
; sin(az) s0), s0 = u x t0.
dv_rays:
    call dv_w_u
    mov dvbx dvt0x
    mov dvby dvt0y
    mov dvbz dvt0z
    call dv_cross
    mov dvs0x dvcx
    mov dvs0y dvcy
    mov dvs0z dvcz
    mulq dvrax BETA t1      ; n = min(ceil(beta A), RCAP), A the range at the axis in voxels
    add t1 65535 t1
    shr t1 16 dv_nring
    min dv_nring RCAP dv_nring
    mulq dvrax EMAX t1      ; the echo band: E(A) + EBAND
    divq t1 RMAX t1
    add t1 EBAND dvband
    mov dvri 0
    wle dvri dv_nring dv_ring
    ret

dv_ring:
    mov dval 0
    ifg dvri 0 dv_alpha
    cos dval dvca
    sin dval dvsa
    mul dvri 6 dvnk
    max dvnk 1 dvnk
    and dvri 1 dvodd
    mov dvrk 0
    wl dvrk dvnk dv_ray
    add dvri 1 dvri
    ret

dv_alpha:
    shl dvri 16 t1
    shl dv_nring 16 t2
    divq t1 t2 t1
    mulq t1 BETA dval
    ret

dv_ray:
    call dv_ray_one
    add dvrk 1 dvrk
    ret

dv_ray_one:
    shl dvrk 1 t1           ; azimuth (2 k + odd) / (2 n_k) turns
    add t1 dvodd t1
    shl t1 16 t1
    shl dvnk 17 t2
    divq t1 t2 t1
    mulq t1 TWOPI dvazi
    cos dvazi dvcaz
    sin dvazi dvsaz
    mulq dvsa dvcaz dvw1
    mulq dvsa dvsaz dvw2
    mulq dvca dvux dvvx
    mulq dvw1 dvt0x t1
    add dvvx t1 dvvx
    mulq dvw2 dvs0x t1
    add dvvx t1 dvvx
    mulq dvca dvuy dvvy
    mulq dvw1 dvt0y t1
    add dvvy t1 dvvy
    mulq dvw2 dvs0y t1
    add dvvy t1 dvvy
    mulq dvca dvuz dvvz
    mulq dvw1 dvt0z t1
    add dvvz t1 dvvz
    mulq dvw2 dvs0z t1
    add dvvz t1 dvvz
    hyp dvvx dvvy t1        ; |v| = 1 to the last bit, as the transform's axis
    hyp t1 dvvz t1
    divq dvvx t1 dvvx
    divq dvvy t1 dvvy
    divq dvvz t1 dvvz
    mulq dvvx dvnx dvcn     ; cos of the incidence on the plane
    mulq dvvy dvny t1
    add dvcn t1 dvcn
    mulq dvvz dvnz t1
    add dvcn t1 dvcn
    ifler dvcn 0
    divq dv_d dvcn dvdist   ; the plane's range along v, at least the range at the axis
    max dvdist dvrax dvdist
    sub dvdist dvrax t1
    ifgr t1 dvband
    ifger dvdist RV
    mulq dvdist dvvx t1     ; the hit point
    add dvkx t1 dvhx
    mulq dvdist dvvy t1
    add dvky t1 dvhy
    mulq dvdist dvvz t1
    add dvkz t1 dvhz
    mov dvcarv 0
    mov dvni 0
    wl dvni dv_nbn dv_carve
    iftr dvcarv
    call dv_emit
    ret

dv_carve:
    call dv_carve_one
    add dvni 1 dvni
    ret

dv_carve_one:               ; carved: inside neighbour j's cone and nearer than what it carves to
    add dvNRB dvni t
    mv t dvjre
    ifler dvjre 0
    add dvNBB dvni t
    mv t dvj
    add dvOXB dvj t
    mv t dvjx
    add dvOYB dvj t
    mv t dvjy
    add dvOZB dvj t
    mv t dvjz
    sub dvhx dvjx dvq1
    sub dvhy dvjy dvq2
    sub dvhz dvjz dvq3
    hyp dvq1 dvq2 t1
    hyp t1 dvq3 dvdq
    ifger dvdq dvjre
    add dvUXB dvj t
    mv t dvjux
    add dvUYB dvj t
    mv t dvjuy
    add dvUZB dvj t
    mv t dvjuz
    mulq dvq1 dvjux dvqa
    mulq dvq2 dvjuy t1
    add dvqa t1 dvqa
    mulq dvq3 dvjuz t1
    add dvqa t1 dvqa
    mulq dvdq COSB t1
    iflr dvqa t1
    mov dvcarv 1
    mov dvni dv_nbn
    ret

; dv_emit: the ray as a line reading from the stop's origin: A = its range, E = max(ESCALE E(D), GRAZE /
; max(cos, CMIN)); logged (direction, range, error) for the host.
dv_emit:
    mulq dvdist EMAX t1
    divq t1 RMAX t1
    mulq t1 ESCALE t1
    max dvcn CMIN t2
    divq GRAZE t2 t2
    max t1 t2 E
    ifl dv_nlog RLOG dv_log_ray
    mov sx dvkx
    mov sy dvky
    mov sz dvkz
    mov dx dvvx
    mov dy dvvy
    mov dz dvvz
    mov A dvdist
    call rd_band
    mov ccol KHEAD
    call line_build
    ret

dv_log_ray:
    mul dv_nlog 5 t1
    add dvLOGB t1 t
    vm dvvx t
    add t 1 t
    vm dvvy t
    add t 1 t
    vm dvvz t
    add t 1 t
    vm dvdist t
    add t 1 t
    vm E t
    add dv_nlog 1 dv_nlog
    ret

; ===========================================================================================================
; dv_refine: the desktop's refinement (local_planes' refine): REFINE damped Gauss-Newton steps that fit the plane
; (n, d) to the stop and its fitted neighbours by the exact erosion, r_j = (d - n . (o_j - o_k)) / cos(max(gamma_j -
; beta, 0)), gamma_j the angle between u_j and n; a step is kept only where it lowers the squared residual. The
; Jacobian is analytic (the desktop differentiates numerically, to 1e-10: the same derivative), the normal turned by
; (a, b) along the tangent basis of n, in 1/TSC rad so that J^T J stays inside Q16.16 (the cost, a sum of squares
; of RSC r, saturates rather than wraps); the damping adds DAMPQ of
; the diagonal (and 1 ulp). Then, as the desktop: the touch point of the refined plane (psi 0 and t0 kept where the
; normal lies in the cone, else t0 away from the normal's side, psi = gamma - beta), a plane that misses its own echo
; by more than E + ANCH moved to it (d = r cos(psi)), and the range at the axis d / cos(psi).
.const REFINE 0             ; Gauss-Newton steps (the desktop's refine; 0: the first-order plane)
.const ANCH 0.25q           ; anchor_tol_m in voxels
.const TSC 256              ; the normal's turns in 1/TSC rad
.const RSC 4                ; the cost sums (RSC res)^2 (a small residual keeps its square), saturating at BIG
.const DAMPQ 0.001q
.var dvgx dvgy dvgz dvgd dvqx dvqy dvqz dvqd dvgi dvi dvjac dvcost dvcost0 dvdox dvdoy dvdoz dvrj dvD dvcg dvsg
.var dvgam dvcc1 dvss1 dvres dvup1 dvup2 dvop1 dvop2 dvk1 dvJa dvJb dvJd
.var dvAaa dvAab dvAad dvAbb dvAbd dvAdd dvRa dvRb dvRd dvl21 dvl31 dvl32 dva22 dva23 dva33 dvb2 dvb3 dvx1 dvx2 dvx3

dv_refine:
    ifler REFINE 0
    mov dvgx dvnx
    mov dvgy dvny
    mov dvgz dvnz
    mov dvgd dv_d
    mov dvgi 0
    wl dvgi REFINE dv_gn_step
    call dv_post
    ret

dv_gn_step:
    mov dvwx dvgx           ; p1, p2: the tangent basis of n (e1, e2 of w = n)
    mov dvwy dvgy
    mov dvwz dvgz
    call dv_basis
    mov dvqx dvgx
    mov dvqy dvgy
    mov dvqz dvgz
    mov dvqd dvgd
    mov dvjac 1
    call dv_residuals
    mov dvcost0 dvcost
    call dv_solve3
    div dvx1 TSC dvx1       ; the turns in radians
    div dvx2 TSC dvx2
    mulq dvx1 dve1x t1      ; the candidate n + a p1 + b p2, normalised, and d + step
    mulq dvx2 dve2x t2
    add dvgx t1 dvqx
    add dvqx t2 dvqx
    mulq dvx1 dve1y t1
    mulq dvx2 dve2y t2
    add dvgy t1 dvqy
    add dvqy t2 dvqy
    mulq dvx1 dve1z t1
    mulq dvx2 dve2z t2
    add dvgz t1 dvqz
    add dvqz t2 dvqz
    hyp dvqx dvqy t1
    hyp t1 dvqz t1
    divq dvqx t1 dvqx
    divq dvqy t1 dvqy
    divq dvqz t1 dvqz
    add dvgd dvx3 dvqd
    mov dvjac 0
    call dv_residuals
    ifl dvcost dvcost0 dv_gn_take
    add dvgi 1 dvgi
    ret

dv_gn_take:
    mov dvgx dvqx
    mov dvgy dvqy
    mov dvgz dvqz
    mov dvgd dvqd
    ret

; dv_residuals: the cost (and with dvjac, J^T J and J^T r) of the plane (dvq, dvqd) over the stop (i = 0) and its
; fitted neighbours.
dv_residuals:
    mov dvcost 0
    mov dvAaa 0
    mov dvAab 0
    mov dvAad 0
    mov dvAbb 0
    mov dvAbd 0
    mov dvAdd 0
    mov dvRa 0
    mov dvRb 0
    mov dvRd 0
    mov dvi 0
    wle dvi dv_cnt dv_res_step
    ret

dv_res_step:
    call dv_res_one
    add dvi 1 dvi
    ret

dv_res_one:
    call dv_res_load
    mulq dvdox dvqx t1      ; D = d - n . (o_j - o_k)
    mulq dvdoy dvqy t2
    add t1 t2 t1
    mulq dvdoz dvqz t2
    add t1 t2 t1
    sub dvqd t1 dvD
    mulq dvjux dvqx dvcg    ; cos and sin of gamma (the sine from the cross product: no cancellation)
    mulq dvjuy dvqy t1
    add dvcg t1 dvcg
    mulq dvjuz dvqz t1
    add dvcg t1 dvcg
    mulq dvjuy dvqz t1
    mulq dvjuz dvqy t2
    sub t1 t2 t1
    mulq dvjuz dvqx t2
    mulq dvjux dvqz t3
    sub t2 t3 t2
    hyp t1 t2 t1
    mulq dvjux dvqy t2
    mulq dvjuy dvqx t3
    sub t2 t3 t2
    hyp t1 t2 dvsg
    atan2 dvsg dvcg dvgam
    mov dvcc1 ONE
    mov dvss1 0
    ifg dvgam BETA dv_res_out
    ifler dvcc1 0           ; the plane is beyond the cone's reach: no residual (the desktop's non-finite ones)
    divq dvD dvcc1 t1
    sub t1 dvrj dvres
    mul dvres RSC t1
    mulq t1 t1 t1
    sub BIG t1 t2           ; a saturating sum: a wrapped cost would take a worse step
    min dvcost t2 dvcost
    add dvcost t1 dvcost
    ift dvjac dv_res_jac
    ret

dv_res_out:                 ; gamma > beta: the cone's nearest direction is beta from the axis
    sub dvgam BETA t1
    cos t1 dvcc1
    sin t1 dvss1
    ret

dv_res_load:                ; i = 0: the stop itself; else its fitted neighbour i - 1
    ife2 dvi 0 dv_res_self dv_res_nb
    ret

dv_res_self:
    mov dvdox 0
    mov dvdoy 0
    mov dvdoz 0
    mov dvjux dvux
    mov dvjuy dvuy
    mov dvjuz dvuz
    mov dvrj dvkr
    ret

dv_res_nb:
    sub dvi 1 t1
    add dvUSB t1 t
    mv t dvj
    add dvOXB dvj t
    mv t t1
    sub t1 dvkx dvdox
    add dvOYB dvj t
    mv t t1
    sub t1 dvky dvdoy
    add dvOZB dvj t
    mv t t1
    sub t1 dvkz dvdoz
    add dvUXB dvj t
    mv t dvjux
    add dvUYB dvj t
    mv t dvjuy
    add dvUZB dvj t
    mv t dvjuz
    add dvRB dvj t
    mv t dvrj
    ret

; dv_res_jac: dpred/da = -(o . p1) / c - D s (u . p1) / (c^2 sin(gamma)) (the second term only where gamma > beta),
; dpred/dd = 1 / c; the turns' columns in 1/TSC rad.
dv_res_jac:
    mulq dvjux dve1x dvup1
    mulq dvjuy dve1y t1
    add dvup1 t1 dvup1
    mulq dvjuz dve1z t1
    add dvup1 t1 dvup1
    mulq dvjux dve2x dvup2
    mulq dvjuy dve2y t1
    add dvup2 t1 dvup2
    mulq dvjuz dve2z t1
    add dvup2 t1 dvup2
    mulq dvdox dve1x dvop1
    mulq dvdoy dve1y t1
    add dvop1 t1 dvop1
    mulq dvdoz dve1z t1
    add dvop1 t1 dvop1
    mulq dvdox dve2x dvop2
    mulq dvdoy dve2y t1
    add dvop2 t1 dvop2
    mulq dvdoz dve2z t1
    add dvop2 t1 dvop2
    mov dvk1 0
    ifg dvss1 0 dv_res_k1
    divq dvop1 dvcc1 t1
    mulq dvk1 dvup1 t2
    add t1 t2 t1
    neg t1 dvJa
    div dvJa TSC dvJa
    divq dvop2 dvcc1 t1
    mulq dvk1 dvup2 t2
    add t1 t2 t1
    neg t1 dvJb
    div dvJb TSC dvJb
    divq ONE dvcc1 dvJd
    mulq dvJa dvJa t1
    add dvAaa t1 dvAaa
    mulq dvJa dvJb t1
    add dvAab t1 dvAab
    mulq dvJa dvJd t1
    add dvAad t1 dvAad
    mulq dvJb dvJb t1
    add dvAbb t1 dvAbb
    mulq dvJb dvJd t1
    add dvAbd t1 dvAbd
    mulq dvJd dvJd t1
    add dvAdd t1 dvAdd
    mulq dvJa dvres t1
    add dvRa t1 dvRa
    mulq dvJb dvres t1
    add dvRb t1 dvRb
    mulq dvJd dvres t1
    add dvRd t1 dvRd
    ret

dv_res_k1:                  ; D s / (c^2 sin(gamma))
    mulq dvD dvss1 t1
    divq t1 dvcc1 t1
    divq t1 dvcc1 t1
    divq t1 dvsg dvk1
    ret

; dv_solve3: (J^T J + damping) x = -J^T r by elimination (the matrix is positive definite: no pivoting).
dv_solve3:
    mulq dvAaa DAMPQ t1
    add dvAaa t1 dvAaa
    add dvAaa 1 dvAaa
    mulq dvAbb DAMPQ t1
    add dvAbb t1 dvAbb
    add dvAbb 1 dvAbb
    mulq dvAdd DAMPQ t1
    add dvAdd t1 dvAdd
    add dvAdd 1 dvAdd
    neg dvRa dvRa
    neg dvRb dvRb
    neg dvRd dvRd
    divq dvAab dvAaa dvl21
    divq dvAad dvAaa dvl31
    mulq dvl21 dvAab t1
    sub dvAbb t1 dva22
    mulq dvl21 dvAad t1
    sub dvAbd t1 dva23
    mulq dvl21 dvRa t1
    sub dvRb t1 dvb2
    mulq dvl31 dvAad t1
    sub dvAdd t1 dva33
    mulq dvl31 dvRa t1
    sub dvRd t1 dvb3
    divq dva23 dva22 dvl32
    mulq dvl32 dva23 t1
    sub dva33 t1 dva33
    mulq dvl32 dvb2 t1
    sub dvb3 t1 dvb3
    divq dvb3 dva33 dvx3
    mulq dva23 dvx3 t1
    sub dvb2 t1 t1
    divq t1 dva22 dvx2
    mulq dvAab dvx2 t1
    mulq dvAad dvx3 t2
    add t1 t2 t1
    sub dvRa t1 t1
    divq t1 dvAaa dvx1
    ret

; dv_post: the refined plane's touch point and incidence, its anchoring, the range at the axis.
dv_post:
    mov dvnx dvgx
    mov dvny dvgy
    mov dvnz dvgz
    mov dv_d dvgd
    mulq dvnx dvux t1       ; side = n - (n . u) u
    mulq dvny dvuy t2
    add t1 t2 t1
    mulq dvnz dvuz t2
    add t1 t2 dvcg
    mulq dvcg dvux t1
    sub dvnx t1 dvbx
    mulq dvcg dvuy t1
    sub dvny t1 dvby
    mulq dvcg dvuz t1
    sub dvnz t1 dvbz
    hyp dvbx dvby t1
    hyp t1 dvbz dvsg
    atan2 dvsg dvcg dvgam
    mov dv_psi 0
    ifg dvgam BETA dv_post_out
    cos dv_psi dvcp
    divq dv_d dvcp t1       ; a plane that misses its echo by more than E + ANCH: moved to it
    sub t1 dvkr t1
    abs t1 t1
    add dvkE ANCH t2
    ifg t1 t2 dv_anchor
    divq dv_d dvcp dvrax
    ret

dv_post_out:                ; the normal outside the cone: t0 away from its side, psi = gamma - beta
    ifle dvsg 0 dv_post_keep
    divq dvbx dvsg t1
    neg t1 dvt0x
    divq dvby dvsg t1
    neg t1 dvt0y
    divq dvbz dvsg t1
    neg t1 dvt0z
    sub dvgam BETA dv_psi
    ret

dv_post_keep:
    ret

dv_anchor:
    mulq dvkr dvcp dv_d
    ret

; ===========================================================================================================
; THE PLANE CONE (Deconvolution.form "plane_cone", PCONE 1; the desktop's rescuemap.mapping.planecone): the echo
; fused as ONE reading over its own cone's voxels, each voxel classified against the fitted plane (n, d) (the
; plane {x : n . (x - o) = d}, n . u > 0). The candidates are the kernel's cone-and-ball enumeration (kernel.asm's
; cone_build .. cone_column, copied by the host under pc_ names with the run's loop calling pc_vstep: the same
; columns, runs and exact test) with the ball r <= L = A + band + PCBALL (A the range at the axis, band = E(A) +
; EBAND, the echo band). Per voxel, with g = n . (c - o) = r cos(psi) and the height h = d - g (one subtraction of
; n_z a step along the run, pc_vstep):
;   1. direction: D = max(d r / g, A) within the band and short of R, as d r <= min(A + band, R - ulp) g (products,
;      scaled by 2^-PSH so that they stay inside a word; g <= 0 fails it too, d r being > 0);
;   2. Region I if -w < h <= w (w = max |n_i| / 2, the naive digital plane), unless a neighbour carves the hit
;      point o + D v (_carved's rule; only the neighbours whose reach passes the plane, pc_cb: a hit point on the
;      plane is at least d_j = d - n . (o_j - o) from o_j, so a neighbour whose reach is below d_j carves none);
;      P the line's Region I P at range D (the end voxel's: r = D);
;   3. Region II if h >= H = max(s_e E(D), k / max(cos, CMIN)) cos: h >= HMAX (a bound of H over the cone, and
;      above w) at once, else h >= s_e E(d), h r >= s_e E(A) g and (h >= k or h r >= (k / CMIN) g), products
;      (E(D) cos = max(d, A g / r), k / max(cos, CMIN) cos = min(k, k g / (CMIN r))); P the line's Region II P at r
;      (the angular term 1; r < D < R, so the line's clip of (R - r)/R at 0 and its cap at PFMAX cannot act);
;   4. otherwise untouched.
; An echo without a fitted plane is fused as its cone (pc_echo_cone), as the desktop's split does.
.space pc_cbj NBMAX         ; the neighbours that can carve the plane: their buffer index and reach
.space pc_cbr NBMAX
.var pcCJB pcCRB pc_ncb pcEA pcband pccap pcdq pcsea pchd pck5 pchmax pcw pcnw pct pcD hp g

dv_pcone:
    ift2 dv_fit pc_plane pc_echo_cone
    ret

pc_plane:                   ; the echo's constants, the neighbours that can carve, then the walk
    ma pc_cbj pcCJB
    ma pc_cbr pcCRB
    mulq dvrax EMAX t1      ; E(A), voxels
    divq t1 RMAX pcEA
    add pcEA EBAND pcband   ; the echo band
    add dvrax pcband t1
    sub RV 1 t2
    min t1 t2 t1            ; D <= A + band and D < R
    shr t1 PSH pccap
    add dvrax pcband L
    add L PCBALL L          ; the ball
    shr dv_d PSH pcdq
    mulq pcEA ESCALE pcsea  ; s_e E(A)
    mulq dv_d EMAX t1
    divq t1 RMAX t1
    mulq t1 ESCALE pchd     ; s_e E(d)
    divq GRAZE CMIN pck5    ; k / CMIN
    abs dvnx t1             ; w = max |n_i| / 2
    abs dvny t2
    max t1 t2 t1
    abs dvnz t2
    max t1 t2 t1
    shr t1 1 pcw
    neg pcw pcnw
    max pchd pcsea pchmax   ; H <= max(s_e E(max(d, A)), k), and Region I comes first: above w
    max pchmax GRAZE pchmax
    add pcw 1 t1
    max pchmax t1 pchmax
    mov pc_ncb 0
    mov dvni 0
    wl dvni dv_nbn pc_cb_step
    mov sx dvkx             ; the walk: the cone from the stop's origin along its axis
    mov sy dvky
    mov sz dvkz
    mov dx dvux
    mov dy dvuy
    mov dz dvuz
    call rd_check
    mov ccol KHEAD
    call pc_build
    ret

pc_cb_step:
    call pc_cb_one
    add dvni 1 dvni
    ret

pc_cb_one:                  ; neighbour dvni into pc_cb if its reach passes d_j - PCEPS
    add dvNRB dvni t
    mv t dvjre
    ifler dvjre 0
    add dvNBB dvni t
    mv t dvj
    add dvOXB dvj t
    mv t t1
    sub t1 dvkx t1
    mulq t1 dvnx t3
    add dvOYB dvj t
    mv t t1
    sub t1 dvky t1
    mulq t1 dvny t2
    add t3 t2 t3
    add dvOZB dvj t
    mv t t1
    sub t1 dvkz t1
    mulq t1 dvnz t2
    add t3 t2 t3
    sub dv_d t3 t3          ; d_j
    sub t3 PCEPS t3
    ifler dvjre t3
    add pcCJB pc_ncb t
    vm dvj t
    add pcCRB pc_ncb t
    vm dvjre t
    add pc_ncb 1 pc_ncb
    ret

; pc_run: the height of the column's first voxel, h = d - n . (wx, wy, u) (called by pc_column before its run).
pc_run:
    mulq dvnx wx t1
    mulq dvny wy t2
    add t1 t2 t1
    mulq dvnz u t2
    add t1 t2 t1
    sub dv_d t1 hp
    ret

pc_vstep:
    call pc_voxel
    add u ONE u
    add key 1 key
    sub hp dvnz hp          ; the next voxel's height: one subtraction a step
    ret

; pc_voxel: cone_voxel's exact test, then the direction check and the regions (section doc).
pc_voxel:
    hyp h u r               ; r = |v|
    ifgr r L                ; beyond the ball
    mulq u dz t1
    add T0 t1 xp            ; distance along the axis
    mulq u dy t1
    sub K1 t1 c1
    mulq u dx t1
    sub t1 K2 cc2
    hyp c1 cc2 t1
    hyp t1 c3 rho           ; distance from the axis
    mulq rho COTB t1
    ifgr t1 xp              ; alpha > beta (or behind the apex)
    sub dv_d hp g           ; g = n . (c - o) = r cos(psi)
    mulq pcdq r t1          ; D = d r / g: within the band and short of R (scaled by 2^-PSH)
    mulq pccap g t2
    ifgr t1 t2
    ifge2 hp pchmax pc_region2 pc_near
    ret

pc_near:                    ; h < HMAX: beyond the plane, Region I, or Region II by the exact bound
    ifler hp pcnw
    ifle2 hp pcw pc_region1 pc_exact2
    ret

pc_exact2:                  ; w < h < HMAX: Region II if h >= H, by products
    iflr hp pchd            ; h >= s_e E(d)
    mulq hp r t3
    mulq pcsea g t2
    iflr t3 t2              ; h r >= s_e E(A) g
    ifge2 hp GRAZE pc_region2 pc_graze
    ret

pc_graze:                   ; h < k: h r >= (k / CMIN) g (the grazing voxel's bound k cos / CMIN)
    mulq pck5 g t2
    ifge t3 t2 pc_region2
    ret

pc_region2:                 ; the line's Region II P at r (line_region2's terms; no clip: r < D < R)
    sub RV r t1
    divq t1 RV tr
    add tr ONE s
    shr s SHV s
    sub F2 s pnew
    call upd_put
    ret

pc_region1:                 ; the hit point o + D v (v = (c - o) / r), unless carved; P the line's at range D
    divq dv_d g pct         ; D / r
    mulq pct r pcD
    ifl pcD dvrax pc_clamp  ; D = max(d / cos(psi), A)
    mulq pct wx t1
    add dvkx t1 dvhx
    mulq pct wy t1
    add dvky t1 dvhy
    mulq pct u t1
    add dvkz t1 dvhz
    mov dvcarv 0
    mov dvni 0
    wl dvni pc_ncb pc_carve
    iftr dvcarv
    sub RV pcD t1           ; line_region2's terms at r = D, then line_region1's P (the end voxel's: r = D)
    divq t1 RV tr
    max tr 0 tr
    add tr ONE s
    shr s SHV s
    mulq s OCC pnew
    add pnew OCC0 pnew
    call upd_put
    ret

pc_clamp:
    mov pcD dvrax
    divq dvrax r pct
    ret

pc_carve:
    call pc_carve_one
    add dvni 1 dvni
    ret

pc_carve_one:               ; dv_carve_one over pc_cb: inside neighbour j's cone and nearer than its reach
    add pcCRB dvni t
    mv t dvjre
    add pcCJB dvni t
    mv t dvj
    add dvOXB dvj t
    mv t dvjx
    add dvOYB dvj t
    mv t dvjy
    add dvOZB dvj t
    mv t dvjz
    sub dvhx dvjx dvq1
    sub dvhy dvjy dvq2
    sub dvhz dvjz dvq3
    hyp dvq1 dvq2 t1
    hyp t1 dvq3 dvdq
    ifger dvdq dvjre
    add dvUXB dvj t
    mv t dvjux
    add dvUYB dvj t
    mv t dvjuy
    add dvUZB dvj t
    mv t dvjuz
    mulq dvq1 dvjux dvqa
    mulq dvq2 dvjuy t1
    add dvqa t1 dvqa
    mulq dvq3 dvjuz t1
    add dvqa t1 dvqa
    mulq dvdq COSB t1
    iflr dvqa t1
    mov dvcarv 1
    mov dvni pc_ncb
    ret

; pc_echo_cone: an echo without a fitted plane is its cone (the desktop's split): sonar_reading's rd_cone and
; cone_build from the buffered stop (its reading already in voxels).
pc_echo_cone:
    mov sx dvkx
    mov sy dvky
    mov sz dvkz
    mov dx dvux
    mov dy dvuy
    mov dz dvuz
    mov A dvkr
    mov E dvkE
    divq A INVRES t1        ; A in metres for the spread's n
    mulq t1 SPQ t1
    mulq t1 t1 t1
    add ONE t1 NN
    add t1 t1 N2
    add E HALF tol
    add A tol L
    sub A tol ALO
    and ALO FLAT2 FLATLIM
    call rd_check
    mov ccol KHEAD
    call cone_build
    ret
